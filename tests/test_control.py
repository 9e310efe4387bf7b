"""MPC in imagination on the real EgoCorridorGoal env: the image-space score, the evaluation seeds, the
loop end to end with both torchrl planners, outcomes taken from the env, and recipes/control.py."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from acvg_rl.control import (GoalViewScore, MPCController, RandomController, ScriptedReference, control_seeds,
                             make_goal_env, run_episode, summarise)
from acvg_rl.envs import EgoCorridorGoalEnv
from acvg_rl.data.recorder import reset_seed
from acvg_rl.evaluation.loading import save_run_model
from acvg_rl.world_model import build_world_model

ROOT = Path(__file__).resolve().parents[1]
DEBUG_MODEL = {"widths": (8, 8, 16), "convlstm_channels": 16, "output_mode": "residual"}  # the debug preset's


def _debug_model(name="acvg"):
    torch.manual_seed(0)
    return build_world_model(name, 32, 2, **({} if name == "copy_last" else DEBUG_MODEL)).eval()


def _mpc(model, env, planner="cem", **kwargs):
    space = env._env.action_space
    return MPCController(model, planner, space.low, space.high, space.high, context=3, horizon=2, candidates=4,
                         top_k=2, optim_steps=1, **kwargs)


def test_score_terms_against_hand_computed_values():
    goal = torch.full((3, 8, 8), -0.2)
    goal[:, :4] = 0.6  # upper half "walls"; the floor window (lower 2 rows, central 4 columns) is -0.2
    current = goal.clone()
    current[:, 6:] = 0.2  # the current frame's floor window differs by 0.4 per channel
    score = GoalViewScore(clearance_weight=1.0, goal_weight=0.5, pool=2, floor_rows=0.25, floor_cols=0.5)
    score.set_goal(goal, current)
    assert score.floor_sigma == pytest.approx(0.05)  # a uniform window: the minimum spread
    assert score.clearance(goal[None]).item() == pytest.approx(1.0)
    # |x - mu|^2 = 3 * 0.4^2 = 0.48 over 2 sigma^2 = 0.005: exp(-96)
    assert score.clearance(current[None]).item() == pytest.approx(math.exp(-96), abs=1e-30)
    # pooled 2x2: only the bottom cells differ, by 0.4 * (2 / 4) rows = 0.2; d = 2 cells of 4 * 0.04 / 4
    assert score.distance(current[None]).item() == pytest.approx(0.02)
    assert score(goal[None]).item() == pytest.approx(1.0 + 0.5 * 1.0)  # clear, and the goal view itself
    assert score(current[None]).item() == pytest.approx(math.exp(-96) + 0.0, abs=1e-6)  # goal gain 0: as far as now
    half = (goal + current) / 2
    assert score(half[None]).item() == pytest.approx(math.exp(-24) + 0.5 * (1 - 0.25), abs=1e-6)


def test_score_needs_a_goal():
    with pytest.raises(RuntimeError, match="set_goal"):
        GoalViewScore()(torch.zeros(1, 3, 8, 8))


def test_evaluation_seeds_are_never_training_floor_plans():
    seeds = control_seeds(1000, 50)
    assert len(set(seeds)) == 50 and all(s % 2 == 1 for s in seeds)
    training = {reset_seed(d, "train", i) for d in range(4) for i in range(1000)}
    assert training.isdisjoint(seeds)


@pytest.mark.parametrize("planner", ["cem", "mppi"])
def test_mpc_loop_runs_end_to_end_on_the_real_env(planner):
    env = make_goal_env(32, max_steps=4)
    controller = _mpc(_debug_model(), env, planner)
    results = [run_episode(env, controller, seed) for seed in control_seeds(0, 2)]
    space = env._env.action_space
    for r in results:
        assert 1 <= r.steps <= 4 and len(r.latencies) == r.steps
        assert [r.success, r.collided, r.truncated].count(True) == 1  # exactly one way to end
    actions = torch.stack(controller.actions) * torch.as_tensor(space.high)
    assert (actions[:, 1].abs() <= 0.35 * space.high[1] + 1e-5).all()  # the planner's turn range
    s = summarise(results)
    assert s["episodes"] == 2 and 0 <= s["success_rate"] <= 1 and s["latency_ms_mean"] > 0


def test_mpc_in_bf16_plans_in_a_bf16_imagination_and_acts_in_range():
    env = make_goal_env(32, max_steps=3)
    controller = _mpc(_debug_model(), env, autocast_dtype=torch.bfloat16)
    assert controller.imagination.autocast_dtype == torch.bfloat16
    controller.imagine = True
    result = run_episode(env, controller, control_seeds(0, 1)[0])
    assert 1 <= result.steps <= 3
    assert controller.imagined.dtype == torch.float32  # the env's specs hold under autocast
    space = env._env.action_space
    actions = torch.stack(controller.actions) * torch.as_tensor(space.high)
    assert (actions.abs() <= torch.as_tensor(space.high) + 1e-5).all()


def test_the_context_holds_the_last_real_frames_and_actions():
    env = make_goal_env(32, max_steps=6)
    controller = _mpc(build_world_model("copy_last", 32, 2), env)
    seen = []
    run_episode(env, controller, 5, on_step=lambda t, td, nxt: seen.append(td.get("frame").clone()))
    assert len(controller.frames) == len(seen) == 6
    state = controller._state()  # as at the last step: warmed on x_3, x_4, then given x_5
    context = controller.imagination._context
    to_float = lambda f: f.permute(2, 0, 1).float() / 127.5 - 1  # noqa: E731
    torch.testing.assert_close(context["frame"], torch.stack([to_float(f) for f in seen[3:5]]))
    torch.testing.assert_close(context["action"], torch.stack(controller.actions[3:5]))
    torch.testing.assert_close(state["frame"], to_float(seen[5]))
    torch.testing.assert_close(state["flow"], to_float(seen[5]) - to_float(seen[4]))


def test_outcomes_are_the_envs_own_terminations():
    """Replay the actions a model-based controller applied in a bare gymnasium env: the same success,
    collision and length. And a goal region covering the start makes every controller succeed on step 1,
    whatever its model imagines; a goal out of reach in the budget makes none succeed."""
    env = make_goal_env(32, max_steps=5)
    controller = _mpc(_debug_model(), env)
    applied = []
    result = run_episode(env, controller, 3, on_step=lambda t, td, nxt: applied.append(td.get("action").numpy()))
    bare = EgoCorridorGoalEnv(image_size=32, max_steps=5)
    bare.reset(seed=3)
    for step, action in enumerate(applied, 1):
        _, _, terminated, truncated, info = bare.step(action)
        if terminated or truncated:
            break
    assert (result.steps, result.success, result.collided, result.truncated) == \
        (step, bool(terminated and info["success"]), bool(info["collided"]), truncated)

    easy = make_goal_env(32, goal_radius=5.0, max_steps=5)
    for ctl in (_mpc(_debug_model(), easy), _mpc(build_world_model("copy_last", 32, 2), easy)):
        r = run_episode(easy, ctl, 7)
        assert (r.success, r.steps) == (True, 1)
    far = make_goal_env(32, goal_distance=3.0, max_steps=3)
    r = run_episode(far, _mpc(_debug_model(), far), 7)
    assert not r.success and r.steps <= 3


def test_references_are_seeded():
    env = make_goal_env(32, max_steps=5)
    space = env._env.action_space
    a = [run_episode(env, RandomController(space.low, space.high), 9).episode_return for _ in range(2)]
    assert a[0] == a[1]
    scripted = ScriptedReference(env._env)
    b = [run_episode(env, scripted, 9).episode_return for _ in range(2)]
    assert b[0] == b[1]


def test_control_recipe_writes_the_table(tmp_path):
    (tmp_path / "acvg").mkdir()
    save_run_model(tmp_path / "acvg" / "model.pt", _debug_model(), "acvg", 32, 2, dict(DEBUG_MODEL))
    out = tmp_path / "control"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "control.py"), f"runs=[{tmp_path / 'acvg'}]", "planners=[cem,mppi]",
         "episodes=2", "task.max_steps=3", "mpc.context=3", "mpc.horizon=2", "mpc.candidates=4", "mpc.top_k=2",
         "mpc.optim_steps=1", f"out={out}", "progress=false"],
        cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "control.json").read_text())
    assert list(report["controllers"]) == ["MPC acvg (cem)", "MPC acvg (mppi)", "MPC copy_last (cem)",
                                           "MPC copy_last (mppi)", "random", "scripted"]
    assert report["seeds"] == control_seeds(1000, 2)
    assert (out / "control.rrd").stat().st_size > 0 and "| MPC acvg (cem) |" in (out / "control.md").read_text()
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 6 * 2


@pytest.mark.parametrize("override, message", [
    ("mpc.context=1", "mpc.context=1: expected an integer >= 2"),
    ("planners=[ilqr]", "planners=['ilqr']: expected a list of cem, mppi"),
    ("references=[oracle]", "references=['oracle']"),
    ("mpc.top_k=9", "mpc.top_k=9: expected at most mpc.candidates=8"),
    ("precision=fp16", "precision=fp16: expected fp32, auto or bf16"),
    ("runs=[/nonexistent/run]", "/nonexistent/run: no model.pt"),
])
def test_control_recipe_bad_config_is_one_line(override, message, tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "control.py"), override, f"out={tmp_path}"],
                          cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1
    assert message in proc.stderr and proc.stderr.strip().startswith("error:") and "Traceback" not in proc.stderr
