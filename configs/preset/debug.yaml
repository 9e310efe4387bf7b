# @package _global_
# Tiny, for tests: 32x32, a few hundred frames, a few steps per phase; the cpu preset's choices otherwise.
data:
  image_size: 32
  num_train_frames: 600
  num_test_frames: 200
model:
  kwargs:
    widths: [8, 8, 16]
    convlstm_channels: 16
    convlstm_activation: tanh
    activation: leaky_relu
    output_mode: warp
    action_head: true
    action_standardize: true
    actor_residual: true
    actor_autoregression: 3  # = context: its change adds to a linear predictor from the last 3 actions
teacher_forcing: {generator: 1.0, dual: 1.0}
loss:
  reduction: mean
  discriminator:
    widths: [4, 4, 4, 4]
context: 3
horizon: 4
test_horizon: 6
batch_size: 2
optim:
  lr: 1.0e-3
  grad_clip: 1.0
  schedule: cosine
  warmup_steps: 2
phases:
  generator: {iterations: 4, epochs: null}
  actor: {iterations: 3, epochs: null}
  dual: {iterations: 3, epochs: null}
checkpoint_every: 2
log_every: 1
health_every: 2
eval:
  max_windows: 4
  batch_size: 4
  interval: {factor: 2, horizon: 4}
  noise: {sigma: 0.2, seeds: [0, 1]}
record:
  num_clips: 1
