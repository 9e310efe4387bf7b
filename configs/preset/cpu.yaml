# @package _global_
# The default: 64x64 embedded data, a small ACVG, the whole job (build, 3 phases, evaluation) in about
# 10 minutes on 2 CPU cores.
model:
  kwargs:
    widths: [16, 32, 64]
    convlstm_channels: 64
batch_size: 8
optim:
  lr: 1.0e-3
phases:
  generator: {iterations: 600, epochs: null}
  actor: {iterations: 150, epochs: null}
  dual: {iterations: 250, epochs: null}
checkpoint_every: 200
log_every: 10
eval:
  max_windows: 96
