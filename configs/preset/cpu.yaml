# @package _global_
# The default: 64x64 embedded data, a small ACVG, the whole job (build, 3 phases, evaluation) on a few CPU
# cores (bf16 and channels_last where the CPU runs them fast). Where it departs from the official architecture
# and objective, and the runs that chose each value and measured the job's time: docs/experiments.md (the
# rounds named below, and "The official objective, switch by switch").
model:
  kwargs:
    widths: [8, 16, 48]          # a 48-channel bottleneck at 1/8 resolution ("Tenth round")
    convlstm_channels: 48        # as wide as the bottleneck
    convlstm_activation: tanh    # a ReLU cell state grows without bound
    activation: leaky_relu       # ReLUs leave the motion path silent on mostly-zero flow maps
    output_mode: warp            # the decoder warps x_t by a predicted displacement field (starts as copy-last)
    action_head: true            # the warp's last layer is linear in the action: the action sets the motion
    action_standardize: true     # actions standardized by the training actions' mean and std ("Second round")
    actor_residual: true         # the actor predicts a change of the action
    actor_autoregression: 5      # = context: the change adds to a linear predictor from the last 5 actions ("Fourth round")
loss:
  reduction: mean      # losses averaged over the horizon, as the official code's means
  discriminator:
    widths: [8, 16, 16, 16]
    kernel_sizes: [3, 3, 3, 3]
teacher_forcing: {generator: 1.0, dual: 1.0}  # the true future actions while the generator trains: it keeps answering "what if" ("Twelfth round")
horizon: 20           # the training horizon is the test horizon, at half the iterations of T=10 ("Fifth round")
batch_size: 8
optim:
  lr: 1.0e-3
  grad_clip: 1.0        # clipped gradients and a cosine schedule with warm-up
  schedule: cosine
  warmup_steps: 20
phases:
  generator: {iterations: 450, epochs: null}
  actor: {iterations: 450, epochs: null}   # as long as the generator's: a short actor phase learnt by chance
  dual: {iterations: 225, epochs: null}
checkpoint_every: 100
log_every: 10
eval:
  max_windows: 96
