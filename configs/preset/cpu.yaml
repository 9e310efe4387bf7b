# @package _global_
# The default: 64x64 embedded data, a small ACVG, the whole job (build, 3 phases, evaluation) in about
# 10 minutes on 2 CPU cores. The generator predicts x_t + F (output_mode=residual, the paper's eq. 3):
# it starts as copy-last and only has to learn the change, which a few hundred CPU steps can; the actor
# likewise predicts the change of the action.
model:
  kwargs:
    widths: [8, 16, 32]
    convlstm_channels: 32
    output_mode: residual
    actor_residual: true      # the actor predicts the change of the action: it starts by holding a_t
loss:
  discriminator:
    widths: [8, 16, 16, 16]
    kernel_sizes: [3, 3, 3, 3]
batch_size: 8
optim:
  lr: 1.0e-3
phases:
  generator: {iterations: 300, epochs: null}
  actor: {iterations: 100, epochs: null}
  dual: {iterations: 150, epochs: null}
checkpoint_every: 100
log_every: 10
eval:
  max_windows: 96
