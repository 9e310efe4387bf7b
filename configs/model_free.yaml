# python recipes/train_model_free.py out=runs/model_free real_steps=N [task=goal|turn_goal] [key=value ...]
# A model-free baseline: torchrl PPO (ClipPPOLoss + GAE) or SAC (SACLoss) trained on the real goal task for `real_steps` real env
# steps, then evaluated on the seeded episodes of recipes/control.py and recipes/train_policy.py. Re-running the
# same command resumes; a finished run only re-evaluates.
defaults:
  - task: goal        # configs/task/: goal (EgoCorridorGoal-v0) | turn_goal (EgoCorridorTurnGoal-v0), train and eval
  - logger: csv       # configs/logger/: csv | tensorboard, under OUT/training/logs
  - _self_
  - model_free: null  # configs/model_free/: tiny (a few hundred real steps at 32 px, short episodes, for tests)
  - override hydra/job_logging: stdout   # log to the console only: no log file in `out`

out: runs/model_free  # the agent's folder: policy.pt, eval.json, episodes.csv, results.md, training/
seed: 0               # network initialisation, sampled actions, minibatches, and the training reset seeds
device: cpu           # cpu | cuda | auto: the networks' updates; the env runs on the CPU
num_threads: 1        # torch CPU threads (null: torch's default)
progress: true        # tqdm bars for training and the episodes

image_size: 64        # the camera's pixels (square), the networks' input
real_steps: ???       # the budget: real env steps the collector draws, a multiple of frames_per_batch
frames_per_batch: 1024   # real steps per iteration; each batch starts a fresh episode (exact resumes)
algorithm: ppo        # ppo: on-policy, each batch fitted and dropped | sac: off-policy, from a replay buffer (sac.*)
ppo_epochs: 4         # PPO: passes over each batch
minibatch: 128        # PPO: frames per gradient step, a divisor of frames_per_batch
lr: 3.0e-4            # Adam, policy and value together
clip_epsilon: 0.2     # PPO's clip of the probability ratio
gamma: 0.99           # discount
lmbda: 0.95           # GAE's lambda (torchrl's spelling)
entropy_coef: 1.0e-3  # weight of the entropy bonus (a one-sample estimate: TanhNormal has no closed form)
critic_coef: 1.0      # weight of the value loss (smooth L1 to GAE's value target)
grad_clip: 0.5        # max gradient norm per step; null: none

sac:                  # algorithm=sac only (lr, gamma and grad_clip above are shared)
  buffer_size: 16384  # the replay buffer: the newest real steps kept (~0.3 MB each at 64 px, in memory and at each checkpoint)
  batch_size: 64      # transitions per SAC update
  updates_per_batch: 256   # SAC updates after each batch of frames_per_batch real steps (0.25 per real step)
  tau: 0.005          # the target critics' soft update per SAC update
  alpha_init: 0.005   # the entropy temperature's start, learned toward -dim(action) entropy; on the scale of the
                      # reward (metres a step): at torchrl's 1.0 the entropy bonus swamps it (docs/control.md)
  random_steps: 1024  # the first real steps at uniformly random actions, before the policy acts

checkpoint_every: 10  # iterations between checkpoints (and one at the end)
keep_checkpoints: 3   # the newest kept in OUT/training/checkpoints
log_every: 1          # iterations between logged scalars

eval:                 # the trained policy (its deterministic action: the squashed mean) on the real env
  episodes: 20        # seeded episodes
  seed: 1000          # reset seeds control_seeds(seed, episodes): odd, floor plans never used in training

# hydra writes nothing (no .hydra/, no log file): the recipe writes only into `out`, and only files it owns
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
