seed: 0
device: auto
precision: auto
channels_last: true
num_threads: 1
run_dir: runs/acvg_tf_dual1
resume: auto
context: 5
horizon: 20
test_horizon: 20
batch_size: 8
teacher_forcing:
  generator: 1.0
  dual: 1.0
optim:
  lr: 0.001
  actor_lr: null
  betas:
  - 0.5
  - 0.999
  grad_clip: 1.0
  schedule: cosine
  warmup_steps: 20
loss:
  p_l1: 1
  p_gdl: 1
  p_action: 2
  flow_weight: 1.0
  gdl_weight: 1.0
  adversarial: true
  adversarial_weight: 0.0001
  margin: 0.3
  margin_skips_generator: false
  reduction: mean
  step_weighting: uniform
  input_action_noise: 0.0
  separate_gradients: false
  actor_through_generator: false
  discriminator_lr: null
  discriminator:
    widths:
    - 8
    - 16
    - 16
    - 16
    kernel_sizes:
    - 3
    - 3
    - 3
    - 3
phases:
  generator:
    iterations: 450
    epochs: null
  actor:
    iterations: 450
    epochs: null
  dual:
    iterations: 225
    epochs: null
  epoch_unit: windows
  only: null
init_checkpoint: null
checkpoint_every: 100
keep_checkpoints: 3
log_every: 10
health_every: 50
eval:
  enabled: true
  split: test
  max_windows: 96
  batch_size: 16
  stride: 1
  metrics:
  - psnr
  - ssim
  - gradient_ratio
  - sharpness_difference
  - lpips
  - vgg_cosine
  - fvd
  - action_error
  weights_dir: null
  action_effect: true
  interval:
    factor: 2
    horizon: 15
  noise:
    sigma: 0.2
    seeds:
    - 0
    - 1
    - 2
  references:
  - copy_last
  - linear
  qualitative_steps: null
  progress: true
record:
  enabled: true
  num_clips: 4
data:
  name: embedded
  format: gym
  path: acvg_rl/EgoCorridor-v0
  dataset_dir: datasets/ego_corridor_64px_20000f_s1
  image_size: 64
  frame_stride: 1
  clip_length: 50
  clip_gap: 10
  num_train_frames: 20000
  num_test_frames: 4000
  action_noise: 0.0
model:
  name: acvg
  kwargs:
    widths:
    - 8
    - 16
    - 48
    convlstm_channels: 48
    convlstm_activation: tanh
    activation: leaky_relu
    output_mode: warp
    action_head: true
    action_standardize: true
    actor_residual: true
    actor_autoregression: 5
logger:
  backend: csv
