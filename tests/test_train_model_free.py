"""recipes/train_model_free.py end to end at a tiny budget: the files it writes, the real env steps it reports,
training seeds disjoint from the evaluation's, resume equivalence, a finished run re-evaluating only, and one-line
config errors."""

import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from acvg_rl.agents import load_policy, make_stochastic_policy
from acvg_rl.config_rules import ConfigError
from acvg_rl.control import control_seeds, make_goal_env
from acvg_rl.world_model import ActionConvention

from recipe_outputs import outcome as _outcome, steps_logged as _steps_logged, weights as _weights

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "train_model_free.py"
TINY = ["model_free=tiny", "progress=false", "num_threads=1"]
TASK = {"id": "acvg_rl/EgoCorridorGoal-v0", "max_steps": 6, "num_pedestrians": 1}
TASK_KWARGS = {"env_id": TASK["id"], "max_steps": 6, "num_pedestrians": 1}


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("train_model_free_recipe", RECIPE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _config(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose(config_name="model_free", overrides=list(overrides))


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory):
    """The recipe's command line, once: 200 real steps in two batches of 100, two real episodes of 10 steps."""
    out = tmp_path_factory.mktemp("model_free") / "ppo"
    proc = subprocess.run([sys.executable, str(RECIPE), f"out={out}", *TINY], cwd=ROOT,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout


def test_recipe_writes_the_agent_its_evaluation_and_the_real_steps_it_drew(whole_run):
    out, stdout = whole_run
    for name in ("policy.pt", "eval.json", "episodes.csv", "results.md", "model_free_config.yaml",
                 "training/config.yaml"):
        assert (out / name).is_file(), name
    report = json.loads((out / "eval.json").read_text())
    assert report["real_env_steps"] == report["real_steps"] == 200 and report["iterations"] == 2
    assert _weights(out)["real_env_steps"] == 200
    assert "PPO trained on 200 real env steps" in (out / "results.md").read_text()
    assert "PPO trained on 200 real env steps" in stdout
    # 10-step episodes: 10 a batch, each batch started on a fresh seed and ended by a reset it never drove
    assert report["training_episodes"] == 20 and report["training_resets"] == 22
    assert report["seeds"] == control_seeds(1000, 2)
    summary = report["summary"]
    assert summary["episodes"] == 2
    assert summary["success_rate"] + summary["collision_rate"] + summary["timeout_rate"] == pytest.approx(1.0)
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [int(r["seed"]) for r in rows] == report["seeds"]
    assert all(1 <= int(r["steps"]) <= 10 for r in rows)
    for name in ("loss_objective", "loss_critic", "loss_entropy", "reward_mean", "success_rate"):
        assert _steps_logged(out, name) == [100, 200], name  # logged by real env steps
    paths = sorted((out / "training" / "checkpoints").glob("ckpt_*.pt"))
    checkpoints = [torch.load(p, weights_only=True) for p in paths]
    assert [c["real_env_steps"] for c in checkpoints] == [100, 200]
    assert [c["next_reset_index"] for c in checkpoints] == [11, 22]
    for k, v in _weights(out)["policy"].items():  # policy.pt is the last update's policy
        assert torch.equal(v, checkpoints[-1]["policy"][k]), k
    assert any(not torch.equal(v, checkpoints[0]["policy"][k]) for k, v in checkpoints[1]["policy"].items())
    assert json.loads((out / ".acvg_outputs.json").read_text())["files"]["policy.pt"] == "train_model_free"


def test_the_saved_policy_loads_and_acts_on_the_real_env_in_the_recorded_convention(whole_run):
    record = _weights(whole_run[0])
    low, high = torch.tensor(record["action_low"]), torch.tensor(record["action_high"])
    agent = load_policy(whole_run[0] / "policy.pt")
    assert agent.kind == "model_free" and agent.convention == ActionConvention.from_record(record)
    assert agent.convention.normalizers == pytest.approx((0.22, 2.84))  # the env's Box high
    by_hand = make_stochastic_policy(record["image_size"], Bounded(low, high, shape=low.shape))
    by_hand.load_state_dict(record["policy"])
    env = agent.real_env(make_goal_env(agent.image_size, **TASK_KWARGS))
    with torch.no_grad():
        rollout = env.rollout(5, agent.policy, tensordict=env.reset(seed=control_seeds(1000, 1)[0]), auto_reset=False)
        with set_exploration_type(ExplorationType.DETERMINISTIC):  # what the recipe's evaluation acts with
            expected = by_hand(rollout.select(*by_hand.in_keys))["action"]
    # loaded, it acts with the deterministic action (recomputed for the 5 steps at once: float noise of the batch)
    torch.testing.assert_close(expected, rollout["action"], rtol=0, atol=1e-5)
    assert rollout["frame"].shape[1:] == (3, 32, 32)
    assert ((rollout["action"] >= low) & (rollout["action"] <= high)).all()
    env.close()


def test_training_episodes_reset_on_even_seeds_never_an_evaluation_seed(recipe):
    env, resets = recipe.make_training_env(32, TASK, seed=3)
    policy = make_stochastic_policy(32, env.action_spec)
    collector = Collector(env, policy, frames_per_batch=15, total_frames=30, reset_at_each_iter=True,
                          auto_register_policy_transforms=False)
    resets.next_index = 0  # as the recipe: the collector's own first reset is redone by the first batch's
    batches = list(collector)
    collector.shutdown()
    stream = [recipe.training_seed(3, i) for i in range(resets.next_index)]
    driven = [s for batch in batches for s in batch["plan_seed"].unique_consecutive().tolist()]
    assert driven[0] == stream[0] and set(driven) <= set(stream) and len(set(driven)) == len(driven)
    assert len(driven) == sum(recipe.episodes_begun(batch) for batch in batches) >= 2 * 15 // 6
    actions = torch.cat([batch["action"] for batch in batches])
    assert not torch.allclose(actions, torch.tanh(torch.cat([batch["loc"] for batch in batches])))  # sampled
    assert all(s % 2 == 0 for s in stream) and len(set(stream)) == len(stream)
    assert not set(stream) & set(control_seeds(1000, 500)) and not set(stream) & set(control_seeds(3, 500))
    with pytest.raises(ValueError, match="training resets take the training stream's seeds"):
        env.reset(seed=7)
    with pytest.raises(RuntimeError, match="floor plan 2000006001, an odd"):
        recipe.check_training_seeds(torch.tensor([4, 2000006001]))
    env.close()


def test_the_stochastic_policy_samples_in_the_box_and_its_deterministic_mode_is_the_squashed_mean(recipe):
    env, _ = recipe.make_training_env(32, TASK, seed=0)
    policy = make_stochastic_policy(32, env.action_spec)
    td = env.reset()
    low, high = env.action_spec.space.low, env.action_spec.space.high
    assert torch.equal(low, -torch.ones(2)) and torch.equal(high, torch.ones(2))  # normalized by the env's Box high
    torch.manual_seed(0)
    with set_exploration_type(ExplorationType.RANDOM):  # as the collector drives it
        samples = torch.stack([policy(td.clone())["action"] for _ in range(20)])
    assert ((samples >= low) & (samples <= high)).all() and samples.std(0).min() > 0
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a, b = policy(td.clone()), policy(td.clone())
    assert torch.equal(a["action"], b["action"])
    assert torch.allclose(a["action"], torch.tanh(a["loc"]), atol=1e-6)
    assert torch.isfinite(policy(td.clone())["action_log_prob"]).all()
    env.close()


def test_two_half_runs_give_the_weights_of_one_and_a_finished_run_only_re_evaluates(whole_run, recipe, tmp_path):
    out = tmp_path / "halves"
    args = [f"out={out}", *TINY]
    recipe.train_model_free(_config(*args, "real_steps=100"))
    assert _weights(out)["real_env_steps"] == 100
    report = recipe.train_model_free(_config(*args))  # the same command with the full budget: resumes at 100
    assert report["real_env_steps"] == 200 and report["training_resets"] == 22
    whole, halves = _weights(whole_run[0]), _weights(out)
    for net in ("policy", "value"):
        assert halves[net].keys() == whole[net].keys()
        for k in whole[net]:
            assert torch.equal(halves[net][k], whole[net][k]), (net, k)
    assert _outcome(out) == _outcome(whole_run[0])

    checkpoints = sorted((out / "training" / "checkpoints").glob("ckpt_*.pt"))
    report = recipe.train_model_free(_config(*args))  # finished: no step, the same episodes again
    assert sorted((out / "training" / "checkpoints").glob("ckpt_*.pt")) == checkpoints
    assert _steps_logged(out, "loss_objective") == [100, 200]
    assert report["real_env_steps"] == 200 and _outcome(out) == _outcome(whole_run[0])
    assert report["training_episodes"] == 20 and report["training_resets"] == 22

    with pytest.raises(ConfigError, match=r"config lr=0.001: .* was trained with lr=0.0003"):
        recipe.train_model_free(_config(*args, "lr=1e-3"))
    with pytest.raises(ConfigError, match=r"config algorithm='sac': .* was trained with algorithm='ppo'"):
        recipe.train_model_free(_config(*args, "algorithm=sac"))
    report = recipe.train_model_free(_config(*args, "sac.tau=0.5"))  # SAC's keys do not shape a PPO run
    assert report["real_env_steps"] == 200 and _outcome(out) == _outcome(whole_run[0])
    from acvg_rl.training.checkpoint import load_latest_checkpoint, save_named_checkpoint

    state, path = load_latest_checkpoint(out / "training" / "checkpoints")
    del state["trained_with"]["algorithm"]  # a checkpoint written before the recipe had SAC
    save_named_checkpoint(path, state)
    assert recipe.train_model_free(_config(*args))["real_env_steps"] == 200
    with pytest.raises(ConfigError, match=r"config real_steps=100: .* is already at real step 200"):
        recipe.train_model_free(_config(*args, "real_steps=100"))


@pytest.mark.parametrize("overrides, message", [
    (["+real_stpes=10"], "config key real_stpes: not a key of configs/model_free.yaml"),
    (["+eval.episode=3"], "config key eval.episode: not a key of configs/model_free.yaml"),
    (["real_steps=250"], "config real_steps=250: expected a multiple of frames_per_batch=100 (e.g. 300)"),
    (["minibatch=30"], "config minibatch=30: expected a divisor of frames_per_batch=100"),
    (["image_size=30"], "config image_size=30: expected a multiple of 8 in [8,"),
    (["clip_epsilon=0"], "config clip_epsilon=0: expected a number in (0, 1]"),
    (["task.id=CartPole-v1"], "config task.id='CartPole-v1': expected one of acvg_rl/EgoCorridorGoal-v0"),
    (["task.num_pedestrians=-1"], "config task (acvg_rl/EgoCorridorGoal-v0): "),
    (["algorithm=dqn"], "config algorithm='dqn': expected one of"),
    (["algorithm=sac", "sac.random_steps=50"], "config sac.random_steps=50: expected a multiple of frames_per_batch=100"),
    (["+sac.bufer_size=10"], "config key sac.bufer_size: not a key of configs/model_free.yaml"),
    (["sac.tau=0"], "config sac.tau=0: expected a number in (0, 1]"),
])
def test_a_bad_config_is_refused_in_one_line(overrides, message, recipe, tmp_path):
    with pytest.raises(ConfigError) as refused:
        recipe.check_config(_config(f"out={tmp_path / 'out'}", *TINY, *overrides))
    assert message in str(refused.value) and "\n" not in str(refused.value)
    assert not (tmp_path / "out").exists()


def test_the_command_line_needs_a_budget_and_refuses_in_one_line(tmp_path):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "mine.txt").write_text("someone else's")
    for args, start in (([f"out={tmp_path / 'new'}", "progress=false"], "error: config real_steps is not set"),
                        ([f"out={out}", *TINY], "error: config out=")):
        proc = subprocess.run([sys.executable, str(RECIPE), *args], cwd=ROOT,
                              env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 1
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(start) and "Traceback" not in proc.stderr, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"] and not (tmp_path / "new").exists()


def test_a_training_seed_whose_plan_has_no_route_is_passed_over(recipe):
    import gymnasium as gym

    from acvg_rl.envs import NoRouteError

    class Planless(gym.Env):  # the goal env's reset on seeds whose floor plan has no usable route
        observation_space = gym.spaces.Discrete(1)
        action_space = gym.spaces.Discrete(1)

        def __init__(self, planless):
            self.planless, self.seeds = set(planless), []

        def reset(self, *, seed=None, options=None):
            if seed in self.planless:
                raise NoRouteError(f"plan seed {seed}: no route")
            self.seeds.append(seed)
            return 0, {}

    stream = [recipe.training_seed(3, i) for i in range(4)]
    env = Planless(stream[1:3])
    resets = recipe.TrainingResets(env, 3)
    resets.reset()
    resets.reset()  # the second and third seeds are passed over: the fourth
    assert env.seeds == [stream[0], stream[3]] and (resets.next_index, resets.skipped) == (4, 2)
    stuck = recipe.TrainingResets(Planless([recipe.training_seed(3, i) for i in range(3)]), 3, max_skips=3)
    with pytest.raises(RuntimeError, match="3 training seeds in a row"):
        stuck.reset()


SAC = ["algorithm=sac"]


def test_sac_trains_the_policy_it_saves_and_two_half_runs_give_the_weights_of_one(recipe, tmp_path):
    whole, halves = tmp_path / "whole", tmp_path / "halves"
    report = recipe.train_model_free(_config(f"out={whole}", *TINY, *SAC))
    assert report["real_env_steps"] == 200 and report["config"]["algorithm"] == "sac"
    saved = _weights(whole)
    assert saved["algorithm"] == "sac" and "loss" in saved and "value" not in saved
    torch.manual_seed(0)  # the recipe's initialisation: the saved policy moved from it
    spec = Bounded(-torch.ones(2), torch.ones(2), shape=(2,))
    initial = make_stochastic_policy(32, spec).state_dict()
    assert any(not torch.equal(initial[k], saved["policy"][k]) for k in initial)
    assert _steps_logged(whole, "loss_qvalue") == [100, 200]
    assert "SAC (200 real steps)" in (whole / "results.md").read_text()
    assert len(list((whole / "training" / "checkpoints").glob("replay_buffer_*.pt"))) == 1  # the newest only

    recipe.train_model_free(_config(f"out={halves}", *TINY, *SAC, "real_steps=100"))
    recipe.train_model_free(_config(f"out={halves}", *TINY, *SAC))  # resumes with the replay buffer of step 100
    resumed = _weights(halves)
    for net in ("policy", "loss"):
        for k in saved[net]:
            assert torch.equal(resumed[net][k], saved[net][k]), (net, k)
    assert _outcome(halves) == _outcome(whole)
    policy = load_policy(halves)
    assert policy.kind == "model_free"


def test_sac_refuses_to_resume_without_its_replay_buffer(recipe, tmp_path):
    out = tmp_path / "sac"
    recipe.train_model_free(_config(f"out={out}", *TINY, *SAC, "real_steps=100"))
    [buffer] = (out / "training" / "checkpoints").glob("replay_buffer_*.pt")
    buffer.write_bytes(b"not a buffer")
    with pytest.raises(ValueError, match=r"replay_buffer_0000000100.pt: not the replay buffer of the checkpoint at "
                                         r"real step 100"):
        recipe.train_model_free(_config(f"out={out}", *TINY, *SAC))
    buffer.unlink()
    with pytest.raises(FileNotFoundError, match=r"is missing; SAC cannot resume without it"):
        recipe.train_model_free(_config(f"out={out}", *TINY, *SAC))
