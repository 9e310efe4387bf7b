"""recipes/train_policy.py end to end on a debug-trained world model: the files it writes, resume equivalence,
a finished run re-evaluating only, one-line config errors, and the trained policy acting on the real env
through load_policy and make_model_env alone; bad policy files."""

import csv
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.data import Bounded

import acvg_rl
from acvg_rl.agents import BehaviourCloningLoss, PolicyFileError, load_policy, make_policy
from acvg_rl.config_rules import ConfigError
from acvg_rl.control import control_seeds, make_goal_env
from acvg_rl.data.dataset import read_metadata
from acvg_rl.training.checkpoint import load_latest_checkpoint, save_checkpoint
from acvg_rl.yaml_file import read_yaml_file

from recipe_outputs import outcome as _outcome, steps_logged as _steps_logged, weights as _weights

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "train_policy.py"
TINY = ["policy=tiny", "progress=false", "num_threads=1"]


def _env(tmp: Path) -> dict:
    return {**os.environ, "ACVG_DATA_DIR": str(tmp / "datasets"), "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def world_model_run(debug_run_folder):
    """A world model trained with the debug preset (embedded data, 32 px): its run folder (conftest's)."""
    return debug_run_folder / "runs" / "acvg"


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("train_policy_recipe", RECIPE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _config(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose(config_name="policy", overrides=list(overrides))


@pytest.fixture(scope="module")
def policy_run(world_model_run, tmp_path_factory):
    """The recipe's command line, once: 4 updates, 2 real episodes of 10 steps at most."""
    out = tmp_path_factory.mktemp("policy") / "policy"
    proc = subprocess.run([sys.executable, str(RECIPE), f"run={world_model_run}", f"out={out}", *TINY], cwd=ROOT,
                          env=_env(out.parent), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout


def test_recipe_writes_the_policy_its_evaluation_and_training(policy_run, world_model_run):
    out, stdout = policy_run
    for name in ("policy.pt", "eval.json", "episodes.csv", "results.md", "policy_config.yaml",
                 "training/config.yaml"):
        assert (out / name).is_file(), name
    report = json.loads((out / "eval.json").read_text())
    train_frames = read_metadata(acvg_rl.run_dataset(world_model_run))["splits"]["train"]["frames"]
    assert report["world_model_real_frames"] == train_frames > 0
    assert f"trained on {train_frames} real env frames" in (out / "results.md").read_text()
    assert f"trained on {train_frames} real env frames" in stdout
    assert report["seeds"] == control_seeds(1000, 2) and all(s % 2 for s in report["seeds"])
    assert report["context"] == 3  # the debug run's own K, from its config.yaml
    assert report["summary"]["episodes"] == 2 and report["imagined_steps"] == 4 * 2 * 2
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [int(r["seed"]) for r in rows] == report["seeds"]
    assert all(1 <= int(r["steps"]) <= 10 for r in rows)
    for name in ("loss_actor", "loss_value", "imagined_reward", "grad_norm_actor", "grad_norm_value"):
        assert _steps_logged(out, name) == [1, 2, 3, 4], name
    paths = sorted((out / "training" / "checkpoints").glob("ckpt_*.pt"))
    checkpoints = [torch.load(p, weights_only=True) for p in paths]
    assert [c["step"] for c in checkpoints] == [2, 4]  # checkpoint_every=2, and the end
    for k, v in _weights(out)["policy"].items():  # policy.pt is the last update's policy
        assert torch.equal(v, checkpoints[-1]["policy"][k]), k
    assert any(not torch.equal(v, checkpoints[0]["policy"][k]) for k, v in checkpoints[1]["policy"].items())
    assert json.loads((out / ".acvg_outputs.json").read_text())["files"]["policy.pt"] == "train_policy"


def test_two_half_runs_give_the_weights_of_one_and_a_finished_run_only_re_evaluates(policy_run, world_model_run,
                                                                                    recipe, tmp_path):
    out = tmp_path / "halves"
    args = [f"run={world_model_run}", f"out={out}", *TINY]
    recipe.train_policy(_config(*args, "steps=2"))
    assert _weights(out)["step"] == 2
    recipe.train_policy(_config(*args))  # the same command with the full steps: resumes at 2
    whole, halves = _weights(policy_run[0]), _weights(out)
    for net in ("policy", "value"):
        assert halves[net].keys() == whole[net].keys()
        for k in whole[net]:
            assert torch.equal(halves[net][k], whole[net][k]), (net, k)
    assert _outcome(out) == _outcome(policy_run[0])

    checkpoints = sorted((out / "training" / "checkpoints").glob("ckpt_*.pt"))
    report = recipe.train_policy(_config(*args))  # finished: no update, the same episodes again
    assert sorted((out / "training" / "checkpoints").glob("ckpt_*.pt")) == checkpoints
    assert _steps_logged(out, "loss_actor") == [1, 2, 3, 4]
    assert [r["steps"] for r in csv.DictReader(open(out / "episodes.csv"))] == \
        [r["steps"] for r in csv.DictReader(open(policy_run[0] / "episodes.csv"))]
    assert report["summary"]["episodes"] == 2

    with pytest.raises(ConfigError, match=r"config batch=3: .* was trained with batch=2"):
        recipe.train_policy(_config(*args, "batch=3"))


def test_the_loaded_policy_acts_on_the_real_env_as_the_recipe_evaluated_it(policy_run, world_model_run):
    out, _ = policy_run
    record = _weights(out)
    low, high = torch.tensor(record["action_low"]), torch.tensor(record["action_high"])
    agent = load_policy(out)  # the policy, its action convention and image size, from policy.pt alone
    assert agent.kind == "imagination" and agent.image_size == 32
    model = acvg_rl.load_world_model(world_model_run)
    assert agent.convention == model.action_convention  # the world model's: its actions mean the same
    by_hand = make_policy(record["image_size"], Bounded(low, high, shape=low.shape))
    by_hand.load_state_dict(record["policy"])
    task = dict(read_yaml_file(out / "policy_config.yaml")["task"])  # the task the recipe evaluated on
    env = agent.real_env(make_goal_env(agent.image_size, task.pop("id"), **task))
    episodes = list(csv.DictReader(open(out / "episodes.csv")))
    for episode in episodes:
        with torch.no_grad():
            rollout = env.rollout(20, agent.policy, tensordict=env.reset(seed=int(episode["seed"])),
                                  auto_reset=False)
            # the same network: its actions, recomputed for the whole episode at once (float noise of the batch)
            torch.testing.assert_close(by_hand(rollout.select(*by_hand.in_keys))["action"], rollout["action"],
                                       rtol=0, atol=1e-5)
        assert rollout["frame"].shape[1:] == (3, 32, 32) and rollout["frame"].abs().max() <= 1
        assert ((rollout["action"] >= low) & (rollout["action"] <= high)).all()
        # the recipe's evaluation of these seeds is this torchrl rollout of the policy
        assert rollout.shape[0] == int(episode["steps"])


def test_the_control_pages_loading_example_runs_as_written(policy_run, tmp_path):
    blocks = [b for b in re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "control.md").read_text(), re.S)
              if "load_policy" in b]
    assert len(blocks) == 1
    (tmp_path / "runs" / "policy").mkdir(parents=True)
    shutil.copy(policy_run[0] / "policy.pt", tmp_path / "runs" / "policy" / "policy.pt")  # policy.pt alone suffices
    code = blocks[0] + "\nassert episode['action'].shape[-1] == 2 and episode.shape[0] >= 1\n"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_a_bad_policy_file_is_one_line(policy_run, world_model_run, tmp_path):
    out, _ = policy_run
    cases = {"missing": tmp_path / "nothing", "a world model's file": world_model_run / "model.pt"}
    (tmp_path / "text.pt").write_text("not a torch file")
    cases["text"] = tmp_path / "text.pt"
    record = _weights(out)
    torch.save({**record, "image_size": 64}, tmp_path / "resized.pt")  # weights of 32 px, a record of 64
    cases["resized"] = tmp_path / "resized.pt"
    for name, path in cases.items():
        with pytest.raises(PolicyFileError) as e:
            load_policy(path)
        assert str(path.name) in str(e.value) and "\n" not in str(e.value), (name, str(e.value))


def test_behaviour_cloning_reads_the_last_context_frame_its_goal_and_the_action_the_log_took_there(recipe):
    torch.manual_seed(0)
    context = TensorDict({"frame": torch.randn(2, 3, 3, 8, 8), "flow": torch.randn(2, 3, 3, 8, 8),
                          "action": torch.randn(2, 3, 2)}, batch_size=[2, 3])
    starts = TensorDict({"state": context, "goal": torch.randn(2, 3, 8, 8)}, batch_size=[2])
    logged = recipe.logged_steps(starts)
    for key, want in (("frame", context["frame"][:, -1]), ("flow", context["flow"][:, -1]),
                      ("goal", starts["goal"]), ("logged_action", context["action"][:, -1])):
        assert torch.equal(logged[key], want), key
    policy = make_policy(8, Bounded(-torch.ones(2), torch.ones(2), shape=(2,)))
    loss = BehaviourCloningLoss(policy)
    acted = policy(logged.clone())["action"]
    expected = ((acted - logged["logged_action"]) ** 2).mean()  # by hand: mean over batch and action dims
    torch.testing.assert_close(loss(logged)["loss_bc"], expected)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    for _ in range(30):
        optimizer.zero_grad()
        loss(logged)["loss_bc"].backward()
        optimizer.step()
    assert loss(logged)["loss_bc"] < 0.2 * expected  # it moves the policy's actions onto the logged ones


def test_behaviour_cloning_alone_trains_the_policy_without_imagination_or_value(world_model_run, recipe, tmp_path):
    out = tmp_path / "bc"
    report = recipe.train_policy(_config(f"run={world_model_run}", f"out={out}", *TINY, "imagination=false",
                                         "bc_weight=1.0", "observations=[frame,goal]"))
    assert load_policy(out / "policy.pt").policy.in_keys == ["frame", "goal"]  # no flow: what it was trained on
    assert _steps_logged(out, "loss_bc") == [1, 2, 3, 4]
    logs = out / "training" / "logs" / "scalars"
    assert not (logs / "loss_actor.csv").exists() and not (logs / "loss_value.csv").exists()
    assert report["imagined_steps"] == 0 and "behaviour cloning" in (out / "results.md").read_text()
    checkpoints = sorted((out / "training" / "checkpoints").glob("ckpt_*.pt"))
    first, last = (torch.load(p, weights_only=True) for p in (checkpoints[0], checkpoints[-1]))
    # the value is never updated: as at the first checkpoint
    assert all(torch.equal(v, first["value"][k]) for k, v in last["value"].items())
    assert any(not torch.equal(v, first["policy"][k]) for k, v in last["policy"].items())
    both = tmp_path / "both"  # with imagination, the Dreamer terms and the cloning term each train it
    recipe.train_policy(_config(f"run={world_model_run}", f"out={both}", *TINY, "bc_weight=1.0"))
    for name in ("loss_bc", "loss_actor", "loss_value"):
        assert _steps_logged(both, name) == [1, 2, 3, 4], name


def test_a_policy_checkpoint_from_before_behaviour_cloning_resumes_as_trained(world_model_run, recipe, tmp_path):
    out = tmp_path / "earlier"
    args = [f"run={world_model_run}", f"out={out}", *TINY]
    recipe.train_policy(_config(*args, "steps=2"))
    ckpt_dir = out / "training" / "checkpoints"
    state, path = load_latest_checkpoint(ckpt_dir)
    for key in ("bc_weight", "imagination"):  # what a checkpoint written before those keys holds
        del state["trained_with"][key]
    save_checkpoint(ckpt_dir, state)
    report = recipe.train_policy(_config(*args))  # resumes: the earlier training had no cloning, with imagination
    assert report["steps"] == 4 and _steps_logged(out, "loss_actor") == [1, 2, 3, 4]
    with pytest.raises(ConfigError, match=r"config bc_weight=0.5: .* was trained with bc_weight=0.0"):
        recipe.train_policy(_config(*args, "steps=6", "bc_weight=0.5"))


@pytest.mark.parametrize("overrides, message", [
    (["imagination=false"], "config imagination=False: expected true, or bc_weight > 0"),
    (["observations=[]"], "config observations=[]: expected at least one of frame, flow, goal"),
    (["observations=[frame,depth]"], "config observations=['frame', 'depth']: expected a list of frame, flow, goal"),
    (["bc_weight=-1"], "config bc_weight=-1: expected a number >= 0"),
    (["batch=0"], "config batch=0: expected an integer in [1, 4096]"),
    (["goal_offset=[6,2]"], "config goal_offset=[6, 2]: expected [lo, hi], integers with 1 <= lo <= hi"),
    (["task.id=CartPole-v1"], "config task.id='CartPole-v1': expected one of acvg_rl/EgoCorridorGoal-v0"),
    (["task.num_pedestrians=-1"], "config task (acvg_rl/EgoCorridorGoal-v0): "),
    (["+stpes=10"], "config key stpes: not a key of configs/policy.yaml"),
    (["+reward.speed=1"], "config key reward.speed: not a key of configs/policy.yaml"),
    (["gamma=1.5"], "config gamma=1.5: expected a number in (0, 1]"),
    (["batch=409", "horizon=11"], "config batch=409 x horizon=11: 4499 imagined frames per update, expected at most"),
])
def test_a_bad_config_is_refused_in_one_line(overrides, message, recipe, tmp_path):
    with pytest.raises(ConfigError) as refused:
        recipe.check_config(_config(f"run={tmp_path / 'none'}", f"out={tmp_path / 'out'}", *overrides))
    assert message in str(refused.value) and "\n" not in str(refused.value)
    assert not (tmp_path / "out").exists()


def test_the_command_line_refuses_in_one_line_and_never_writes_into_a_folder_it_does_not_own(world_model_run,
                                                                                            tmp_path):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "mine.txt").write_text("someone else's")
    for target in (out, world_model_run):
        proc = subprocess.run([sys.executable, str(RECIPE), f"run={world_model_run}", f"out={target}", *TINY],
                              cwd=ROOT, env=_env(tmp_path), capture_output=True, text=True, timeout=120)
        assert proc.returncode == 1
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: config out=") and "Traceback" not in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
    assert not (world_model_run / "policy.pt").exists() and not (world_model_run / "training").exists()


def test_the_imagined_rewards_page_scores_each_driver_from_the_same_contexts(policy_run, world_model_run):
    """docs/control.md's table of what the imagination rewards, on the debug run and the tiny policy."""
    spec = importlib.util.spec_from_file_location("imagined_rewards", ROOT / "docs" / "experiments" / "imagined_rewards.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    rows = {r["driver"]: r for r in script.imagined_rewards(str(world_model_run), [str(policy_run[0])], contexts=4,
                                                              horizon=3)}
    assert list(rows)[-1] == f"policy {policy_run[0]}" and len(rows) == 6
    convention = acvg_rl.load_world_model(world_model_run).action_convention
    low, high = convention.low[0], convention.high[0]
    assert abs(rows["stopped"]["speed"] - low) < 1e-5  # the slowest of the training range
    assert abs(rows["straight, full speed"]["speed"] - high) < 1e-5
    assert abs(rows["straight, half speed"]["speed"] - high / 2) < 1e-5
    # the same contexts and the same clearance term: the speed bonus (0.5 v / v_max) is all that parts two drivers
    # whose clearance matches at the first imagined step (both start from the same real frame)
    assert all(len(r["clearance"]) == 3 for r in rows.values())
    assert abs(rows["straight, full speed"]["clearance"][0] - rows["straight, half speed"]["clearance"][0]) < 0.2
