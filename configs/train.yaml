# python recipes/train_acvg.py [preset=cpu|debug|paper] [data=embedded|roam|npz|png_csv|built] [model=acvg|acvg_fa|acpnet|vanet|mcnet] [key=value ...]
defaults:
  - _self_
  - data: embedded
  - model: acvg
  - logger: csv
  - preset: cpu

seed: 0
device: auto          # auto (cuda if available) | cpu | cuda
precision: auto       # auto: bf16 autocast on CUDA and on CPUs with AVX512-BF16 or AMX, fp32 elsewhere | fp32 | bf16
channels_last: true   # NHWC weights and activations (same results; faster convolutions at few channels)
num_threads: null     # torch CPU threads (null: torch's default)
run_dir: runs/${model.name}
resume: auto          # auto: resume if run_dir holds a checkpoint | true: must resume | false: refuse a non-empty run_dir

context: 5            # K observed frames
horizon: 10           # T predicted frames in training
test_horizon: 20      # T predicted frames at evaluation
batch_size: 8
# While the generator trains, the probability that a predicted step is fed the true future action a_t instead
# of the phase's (held a_{K-1} in phase 1, the actor's in phase 3). 0 = the paper; 1 = teacher forcing.
teacher_forcing: 0.0

optim:
  lr: 1.0e-4
  actor_lr: null      # the actor's optimizer in the actor and dual phases; null: lr
  betas: [0.5, 0.999]
  grad_clip: null     # max gradient norm, null for none
  schedule: constant  # constant | cosine (each phase decays to 5% of lr)
  warmup_steps: 0     # linear learning-rate warm-up at the start of each phase

loss:
  p_l1: 1             # the paper's lambda_1 (exponent of the frame and flow error)
  p_gdl: 1            # lambda_2 (exponent of the gradient-difference term)
  p_action: 2         # lambda_a (exponent of the action error)
  flow_weight: 1.0
  gdl_weight: 1.0     # the gradient-difference terms (frames and flows) against the L1 terms (1 in the paper)
  adversarial: true
  adversarial_weight: 1.0e-4
  kl_weight: 1.0e-4    # a stochastic generator's (model.kwargs.stochastic_channels > 0) KL(posterior || prior), SVG's beta
  feature_matching_weight: 0.0  # L1 between the discriminator's activations on real and imagined clips (pix2pixHD)
  margin: 0.3         # MCNet's rule for skipping discriminator / generator updates
  margin_skips_generator: false  # true (official): when the rule blocks the generator, skip its whole update
  reduction: sum      # sum over the T steps (the paper's sums) | mean (the official code's means)
  step_weighting: uniform  # uniform (the paper) | inverse_error: each step's term by 1 / its batch-mean error
                           # (detached, mean weight 1): the gradient of the mean log error, as average PSNR weighs frames
  input_action_noise: 0.0  # std of N(0, s) on the normalized actions the model reads (context, given), targets clean:
                           # trains for noisy odometry (the paper's sigma = 0.2 ablation is on the inputs only)
  input_action_noise_share: 1.0  # the share of windows (drawn per window) whose actions get that noise
  input_action_noise_on: model   # model: everything reads the noisy actions | generator: the generator only,
                                 # the actor reads them clean (it learns as without the noise)
  separate_gradients: false  # dual phase: true (official) = frame losses train the generator, the action loss the actor
  actor_through_generator: false # actor phase: false (official) = the frozen generator runs without a graph and the
                                 # action loss trains the actor through its own recurrence only; true = also back
                                 # through the imagined frames, whose closed-loop gradients explode (docs/experiments.md)
  discriminator_lr: null   # null: optim.lr
  discriminator_kind: window  # window: one logit per clip (MCNet's) | patch: one per patch of every predicted
                              # frame beside its predecessor, at several scales (PatchGAN, pix2pixHD)
  discriminator: {}   # the window discriminator's build_discriminator kwargs: widths, kernel_sizes, negative_slope
  patch_discriminator: {widths: [16, 32], scales: 2}  # the patch discriminator's: widths, scales, negative_slope

# Phase lengths: iterations, or epochs (passes over the training frames) when iterations is null.
phases:
  generator: {iterations: null, epochs: 1000}
  actor: {iterations: null, epochs: 500}
  dual: {iterations: null, epochs: 1000}
  epoch_unit: windows # an epoch: windows = every training frame about once | clips = one window per clip (official)
  only: null          # run one phase alone (generator | actor | dual), e.g. starting from init_checkpoint
init_checkpoint: null # a checkpoint (file) whose model weights initialize this run

checkpoint_every: 500 # steps
keep_checkpoints: 3
log_every: 20
health_every: 50     # steps between network-health measures in the logs (dead units, activation and
                     # gradient norms per block, the prediction's sensitivity to the actions); 0: never

# The held-out evaluation at the end of a run (the same code as recipes/evaluate.py, configs/evaluate.yaml).
eval:
  enabled: true
  split: test
  max_windows: null   # null: every window of the split
  batch_size: 16
  stride: 1           # test sampling interval, in frames of the built dataset
  metrics: [psnr, ssim, gradient_ratio, sharpness_difference, lpips, vgg_cosine, fvd, action_error]
  weights_dir: null   # LPIPS/VGG16/I3D weight files; null: $TORCH_HOME/hub/checkpoints. Missing: "not computed"
  action_effect: true # also run action-conditioned models with a_(K-1) held and with the true future actions
  interval: {factor: 2, horizon: 15}      # the paper's ablation: test interval x factor, K -> 15 (factor 0: off)
  noise: {sigma: 0.2, seeds: [0, 1, 2]}   # the paper's ablation: N(0, sigma) on the action inputs (sigma 0: off)
  references: [copy_last, linear]
  qualitative_steps: null   # predicted steps (1-based) shown in example.png; null: about 10 evenly spaced
  progress: true

record:
  enabled: true       # a rerun .rrd of predicted vs true clips and actions
  num_clips: 4

hydra:
  run:
    dir: ${run_dir}
  output_subdir: .hydra
  job:
    chdir: false
