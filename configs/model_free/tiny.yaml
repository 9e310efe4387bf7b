# @package _global_
# Tiny, for tests and a first check: 200 real steps at 32 px in two iterations, two short real episodes.
image_size: 32
real_steps: 200
frames_per_batch: 100
ppo_epochs: 2
minibatch: 50
checkpoint_every: 1
sac:                # algorithm=sac: the first batch at random, three small updates a batch
  random_steps: 100
  updates_per_batch: 3
  batch_size: 16
eval:
  episodes: 2
task:
  max_steps: 10
