# python recipes/control.py runs=[runs/acvg,runs/acvg_fa] [key=value ...]
# Model-predictive control on the real EgoCorridorGoal env: each run's world model (a folder of
# recipes/train_acvg.py, or its model.pt) plans with every planner in `planners`, next to the references.
defaults:
  - task: goal        # configs/task/: goal (EgoCorridorGoal-v0) | turn_goal (EgoCorridorTurnGoal-v0): task.id, kwargs
  - _self_
  - override hydra/job_logging: stdout   # log to the console only: no log file in `out`

runs: []              # run folders or model.pt files (MPC with each model)
references: [copy_last, random, scripted]   # copy_last: MPC with a model that knows nothing; also straight
                      # (full speed ahead) and route_oracle (privileged: the true pose along the route, turn_goal only)
planners: [cem]       # cem | mppi (torchrl's CEMPlanner / MPPIPlanner); every MPC row runs with each
episodes: 20          # seeded episodes per controller, the same floor plans for all
seed: 1000            # evaluation reset seeds: recorder.reset_seed(seed, "test", i), odd, never a training plan
image_size: null      # null: the runs' (they must agree); 64 with references only
out: runs/control     # the run folder: control.json, episodes.csv, control.md, control.rrd
overwrite: false      # true: also write into a non-empty folder it did not create (never over a file it did not write)
device: cpu           # cpu | cuda | auto
num_threads: 1        # torch CPU threads (null: torch's default)
precision: fp32       # the imagined steps: fp32 | auto (bf16 autocast where fast: CUDA with bf16, CPUs with
                      # AVX512-BF16 or AMX) | bf16. bf16 decides faster on CPUs with AMX (benchmarks/results.md,
                      # "Planning"); fp32 keeps the choices of docs/control.md
channels_last: true   # the models' weights NHWC: the same choices to float rounding, faster convolutions on CPUs
progress: true

action_normalizers: null   # for runs whose model.pt records none (and copy_last without runs): null, the env's action-space high

mpc:
  context: 5          # K real frames the model is warmed up on every real step (>= 2)
  horizon: 3          # imagined steps per candidate
  candidates: 8
  top_k: 3
  optim_steps: 2      # planner iterations; 0 with priors=[actor]: no search, the actor's own action (the prior's ablation)
  temperature: 10.0   # mppi only: weights exp(temperature * return)
  warm_start: window  # window: warm up over the last K frames every step | carry: step the last decision's state once
  compile: false      # true: the generator's step through torch.compile (inductor, frozen weights): compiles at the first decisions, then decides faster
  speed_weight: 0.5   # reward + speed_weight * v / v_max per imagined step (the planned action; v_max: the range's)
  priors: [none]      # none | actor (plans as corrections to the model's actor: ActorPrior); every MPC row runs with each
  action_bounds: null # [[low_v, low_w], [high_v, high_w]] normalized, the range the planner searches; null: the model's training range

score:                # GoalViewReward (acvg_rl/control/rewards.py): pictures only
  clearance_weight: 1.0
  goal_weight: 0.5
  pool: 8
  floor_rows: 0.25
  floor_cols: 0.5

record:
  enabled: true       # control.rrd: one episode, real and imagined frames side by side
  controller: null    # its label in the table; null: the first MPC row
  episode: 0          # which episode (index into the seeds)

# hydra writes nothing (no .hydra/, no log file): control writes only into `out`, and only files it owns
# (acvg_rl/reporting/output_folder.py); the resolved config goes there as control_config.yaml
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
