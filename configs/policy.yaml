# python recipes/train_policy.py run=runs/acvg out=runs/policy [task=goal|turn_goal] [key=value ...]
# A goal-conditioned policy trained inside a world model's imagination with torchrl's DreamerActorLoss and
# DreamerValueLoss, then run on the real goal task. Re-running the same command resumes; a finished run
# only re-evaluates.
defaults:
  - task: goal        # configs/task/: goal (EgoCorridorGoal-v0) | turn_goal (EgoCorridorTurnGoal-v0), the evaluation's
  - logger: csv       # configs/logger/: csv | tensorboard, under OUT/training/logs
  - _self_
  - policy: null      # configs/policy/: tiny (a few small updates and short episodes, for tests)
  - override hydra/job_logging: stdout   # log to the console only: no log file in `out`

run: ???              # the world model: a run folder of recipes/train_acvg.py (its model.pt, config.yaml, dataset)
out: runs/policy      # the policy's folder: policy.pt, eval.json, episodes.csv, results.md, training/
seed: 0               # network initialisation and the contexts drawn (torch's generator)
device: cpu           # cpu | cuda | auto: training; the real episodes run on the CPU
num_threads: 1        # torch CPU threads (null: torch's default)
progress: true        # tqdm bars for training and the episodes

steps: 2000           # actor and value updates
batch: 16             # imagined trajectories per update, each from its own real context
horizon: 10           # imagined steps per trajectory (DreamerActorLoss's imagination_horizon)
gamma: 0.99           # discount of the lambda-returns (Dreamer's)
lmbda: 0.95           # TD(lambda)'s lambda (torchrl's spelling; Dreamer's value)
actor_lr: 8.0e-5      # Adam, the policy (Dreamer's)
value_lr: 8.0e-5      # Adam, the value (Dreamer's)
grad_clip: 100.0      # max gradient norm of each network per update (Dreamer's); null: none
context: null         # K real frames imagination warms up on; null: the run's own context (its config.yaml), else 5
goal_offset: [5, 20]  # hindsight goals: the real frame lo..hi steps after the context's last (a view the robot reached)

reward:               # per imagined step: GoalViewReward (pictures only) + ForwardSpeedReward (the action)
  clearance_weight: 1.0   # how floor-like the window just ahead looks
  goal_weight: 0.5        # progress toward the goal picture (log-ratio of pooled distances)
  speed_weight: 0.5       # x the normalized forward speed: no picture says "drive"

observations: [frame, flow, goal]   # what the policy and value read (frame x_t, flow x_t - x_(t-1), goal picture)
bc_weight: 0.0        # + bc_weight x the squared error to the logged action at each real context's last frame, its goal as above (offline RL's behaviour regulariser); 0: none
imagination: true     # false: no Dreamer losses, nothing imagined: behaviour cloning alone (bc_weight > 0), the no-model reference

checkpoint_every: 100 # updates between checkpoints (and one at the end)
keep_checkpoints: 3   # the newest kept in OUT/training/checkpoints
log_every: 10         # updates between logged scalars

eval:                 # the trained policy on the real env, through make_model_env
  episodes: 20        # seeded episodes
  seed: 1000          # reset seeds control_seeds(seed, episodes): odd, floor plans never in any training data

# hydra writes nothing (no .hydra/, no log file): the recipe writes only into `out`, and only files it owns
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
