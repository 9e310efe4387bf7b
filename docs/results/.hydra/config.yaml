runs:
- runs/compare_w48/acvg
- runs/compare_w48/acvg_fa
- runs/compare_w48/acpnet
- runs/compare_w48/vanet
- runs/compare_w48/mcnet
dataset: null
out: docs/results
device: auto
num_threads: null
context: 5
horizon: 20
eval:
  split: test
  max_windows: null
  batch_size: 16
  stride: 1
  metrics:
  - psnr
  - ssim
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
    - 3
    - 4
  references:
  - copy_last
  - linear
  qualitative_steps: null
  progress: true
record:
  enabled: true
  num_clips: 4
