# @package _global_
# The paper's set-up: 128x128, K=5, T=10 in training and 20 at test, batch 8, Adam lr 1e-4 (beta1 0.5),
# 1000 / 500 / 1000 epochs; the official code's widths (32/64/128, ConvLSTM 128). Meant for GPUs.
data:
  image_size: 128
model:
  kwargs:
    widths: [32, 64, 128]
    convlstm_channels: 128
loss:
  reduction: mean     # the official code's means over batch, time and pixels
context: 5
horizon: 10
test_horizon: 20
batch_size: 8
optim:
  lr: 1.0e-4
  betas: [0.5, 0.999]
phases:
  epoch_unit: clips   # the official code's epoch: one 15-frame window per 50-frame clip
  generator: {iterations: null, epochs: 1000}
  actor: {iterations: null, epochs: 500}
  dual: {iterations: null, epochs: 1000}
checkpoint_every: 1000
log_every: 50
