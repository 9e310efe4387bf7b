"""EgoCorridorTurnGoal-v0: the goal hidden around a junction 2-4 m along the route, crossing walkers, the
task's terminations, the privileged route oracle and straight-ahead references, and the recipe's task choice."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

from acvg_rl.control import RouteOracle, StraightAhead, control_seeds, make_goal_env, run_episode
from acvg_rl.envs import (EGO_CORRIDOR_GOAL_ID, EGO_CORRIDOR_TURN_GOAL_ID, EgoCorridorGoalEnv,
                          EgoCorridorTurnGoalEnv, FloorPlan, cast_rays)
from acvg_rl.envs.turn_goal_task import route_distance_to_go

ROOT = Path(__file__).resolve().parents[1]
SEEDS = control_seeds(1000, 6)  # evaluation seeds: odd, floor plans never used in training
# A 6 m straight corridor (y in [0.5, 1.5]) closed at both ends (x = 0.5 and x = 6.5).
CORRIDOR = FloorPlan.from_ascii([
    "##############",
    "#............#",
    "#............#",
    "##############",
])


def _route_length(route: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_registered_and_valid_through_torchrl_gymenv():
    env = gym.make(EGO_CORRIDOR_TURN_GOAL_ID, image_size=32)
    assert isinstance(env.unwrapped, EgoCorridorTurnGoalEnv) and isinstance(env.unwrapped, EgoCorridorGoalEnv)
    assert set(env.observation_space.spaces) == {"frame", "goal"}
    check_env_specs(GymEnv(EGO_CORRIDOR_TURN_GOAL_ID, image_size=32), seed=3)
    assert isinstance(make_goal_env(32, EGO_CORRIDOR_TURN_GOAL_ID)._env.unwrapped, EgoCorridorTurnGoalEnv)
    with pytest.raises(ValueError, match="task id 'acvg_rl/EgoCorridor-v0': expected one of"):
        make_goal_env(32, "acvg_rl/EgoCorridor-v0")


def test_same_seed_same_episode_other_seed_other_route():
    env = EgoCorridorTurnGoalEnv(image_size=24)
    actions = [np.array([0.2, 0.4 * math.sin(t)], dtype=np.float32) for t in range(6)]
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=SEEDS[0])
        frames = [obs["frame"]] + [env.step(u)[0]["frame"] for u in actions]
        runs.append((obs["goal"], np.stack(frames), info["goal"], env.route.copy(), env.crowd.positions.copy()))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
    _, other = env.reset(seed=SEEDS[1])
    assert other["plan_seed"] == SEEDS[1] and not np.array_equal(other["goal"], runs[0][2])


@pytest.mark.parametrize("seed", SEEDS)
def test_goal_is_out_of_sight_at_the_start(seed):
    env = EgoCorridorTurnGoalEnv(image_size=32)
    obs, info = env.reset(seed=seed)
    x, y, _ = info["pose"]
    gx, gy, _ = info["goal"]
    assert not env.goal_in_sight()
    # The renderer's own rays, from the start toward the goal and its rim, meet a wall before they arrive:
    # no heading of the camera shows the goal region.
    rim = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    targets = np.array([(gx, gy)] + [(gx + env.goal_radius * math.cos(a), gy + env.goal_radius * math.sin(a))
                                     for a in rim])
    offsets = targets - (x, y)
    dist = np.hypot(*offsets.T)
    hits = cast_rays(env.plan, float(x), float(y), offsets[:, 0] / dist, offsets[:, 1] / dist)
    assert (hits.dist < dist - 0.05).all()
    # ...and the goal view is another place: far from the start frame, which the env renders identically.
    np.testing.assert_array_equal(obs["goal"], env.renderer.render(env.plan, *env.goal)[0])
    assert np.abs(obs["frame"].astype(int) - obs["goal"].astype(int)).mean() > 15


@pytest.mark.parametrize("seed", SEEDS)
def test_goal_is_2_to_4_m_along_a_route_that_turns_at_a_junction(seed):
    env = EgoCorridorTurnGoalEnv(image_size=16)
    _, info = env.reset(seed=seed)
    route, j = env.route, env.turn_node
    plan = env.plan
    assert 2.0 <= _route_length(route) <= 4.0 + 1e-6
    np.testing.assert_allclose(route[0], info["pose"][:2], atol=1e-5)
    np.testing.assert_allclose(route[-1], info["goal"][:2], atol=1e-5)
    np.testing.assert_allclose(route[1], plan.nodes[j], atol=1e-5)  # the first corner is the junction
    assert len(plan.neighbours[j]) >= 3
    first, second = route[1] - route[0], route[2] - route[1]
    assert abs(np.dot(first, second)) < 1e-4 * np.linalg.norm(first) * np.linalg.norm(second)  # a 90-degree turn
    assert np.linalg.norm(route[1] - route[0]) > 0.5  # starts in the corridor, not in the junction
    assert _route_length(route[1:]) >= env.turn_clearance - 1e-6  # the goal lies in the branch, past the junction
    heading = math.atan2(first[1], first[0])
    assert abs(_wrap(float(info["pose"][2]) - heading)) <= env.heading_jitter + 1e-5
    assert info["goal"][2] == pytest.approx(math.atan2(second[1], second[0]), abs=1e-4)  # the goal view faces on
    assert not env._hits_wall(*info["pose"][:2]) and not plan.is_wall(*info["goal"][:2])
    assert info["goal_distance"] > env.goal_radius


def test_crossing_walkers_head_into_the_turn_junction_from_its_other_branches():
    env = EgoCorridorTurnGoalEnv(image_size=16, num_pedestrians=0, crossing_pedestrians=3)
    env.reset(seed=SEEDS[2])
    j, route, crowd = env.turn_node, env.route, env.crowd
    node = env.plan.nodes[j].astype(np.float64)
    legs = [(route[0] - route[1]) / np.linalg.norm(route[0] - route[1]),
            (route[2] - route[1]) / np.linalg.norm(route[2] - route[1])]
    assert len(crowd) == 3 and crowd.target == [j] * 3
    for n in range(3):
        far = env.plan.nodes[crowd.prev[n]].astype(np.float64)
        branch = (far - node) / np.linalg.norm(far - node)
        assert crowd.prev[n] in env.plan.neighbours[j] and crowd.speed[n] > 0
        assert all(np.dot(branch, leg) < 0.5 for leg in legs)  # neither the way in nor the way to the goal
        along = np.dot(np.asarray(crowd.base[n]) - node, branch)
        assert 0 < along < np.linalg.norm(far - node)  # on that branch, walking toward the junction
        np.testing.assert_allclose(np.asarray(crowd.base[n]), node + along * branch, atol=1e-6)
    default = EgoCorridorTurnGoalEnv(image_size=16)
    default.reset(seed=SEEDS[2])
    assert len(default.crowd) == default.num_pedestrians + default.crossing_pedestrians == 5
    default.reset(seed=SEEDS[2], options={"pedestrians": [(1.0, 1.0)]})  # given walkers replace them all
    assert len(default.crowd) == 1


def test_success_collision_and_budget_are_the_goal_tasks():
    env = EgoCorridorTurnGoalEnv(image_size=16, floor_plan=CORRIDOR, num_pedestrians=0, max_steps=30)
    _, info = env.reset(options={"pose": (1.0, 1.0, 0.0), "goal": (1.5, 1.0)})
    np.testing.assert_allclose(env.route, [(1.0, 1.0), (1.5, 1.0)])
    for step in range(1, 40):
        _, reward, terminated, truncated, info = env.step(np.array([0.22, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    # 0.022 m a step: the distance 0.5 - 0.022 n first drops to <= 0.3 at n = 10.
    assert (step, terminated, truncated, info["success"], info["collided"]) == (10, True, False, True, False)
    env.reset(options={"pose": (0.75, 1.0, math.pi), "goal": (3.0, 1.0)})  # facing the end wall at x = 0.5
    for step in range(1, 40):
        _, reward, terminated, truncated, info = env.step(np.array([0.22, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert (step, terminated, info["success"], info["collided"]) == (6, True, False, True) and reward < -0.9
    env.reset(options={"pose": (2.0, 1.0, 0.0), "goal": (4.0, 1.0)})
    for step in range(1, 40):
        _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        if terminated or truncated:
            break
    assert (step, terminated, truncated, info["success"]) == (30, False, True, False)


def test_distance_to_go_is_measured_along_the_route():
    route = np.array([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)])  # 2 m east, then 2 m north
    cases = {(0.0, 0.0): 4.0, (1.0, 0.0): 3.0, (2.0, 1.0): 1.0, (2.0, 2.0): 0.0,
             (1.0, 0.5): 1.0 + 2.0 + 0.5,   # nearest on the first leg, half a metre off it
             (2.5, 1.5): 0.5 + 0.5,         # nearest on the second leg
             (-1.0, 0.0): 4.0 + 1.0}        # behind the start
    for position, expected in cases.items():
        assert route_distance_to_go(route, np.array(position)) == pytest.approx(expected)


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_reward_is_the_progress_along_the_route(seed):
    env = EgoCorridorTurnGoalEnv(image_size=16)
    _, info = env.reset(seed=seed)
    low, high = env.goal_distance_range
    # The start lies on the route: what is left is the whole route, longer than the straight line to the goal.
    assert info["route_distance"] == pytest.approx(_route_length(env.route)) and low <= info["route_distance"] <= high
    assert info["route_distance"] > info["goal_distance"] + 0.1
    oracle, start, total = RouteOracle(env), info["route_distance"], 0.0
    oracle.reset(seed, None)
    for _ in range(60):
        _, reward, terminated, truncated, info = env.step(oracle(None).numpy())
        total += reward
        if terminated or truncated:
            break
    assert not (terminated or truncated) and info["route_distance"] < start - 0.5  # it came on along the route
    assert total == pytest.approx(start - info["route_distance"])  # the step rewards add up to the metres gained


def test_driving_straight_never_arrives():
    env = make_goal_env(16, EGO_CORRIDOR_TURN_GOAL_ID)
    results = [run_episode(env, StraightAhead(env._env.action_space.high), seed) for seed in SEEDS]
    assert not any(r.success for r in results)
    assert sum(r.collided for r in results) >= len(SEEDS) // 2  # into a wall, mostly: the turn needs steering


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_the_route_oracle_reaches_the_hidden_goal(seed):
    env = make_goal_env(16, EGO_CORRIDOR_TURN_GOAL_ID)
    r = run_episode(env, RouteOracle(env._env), seed)
    assert (r.success, r.collided, r.truncated) == (True, False, False)
    assert r.steps < env._env.unwrapped.max_steps


def test_references_actions_and_the_oracle_refuses_a_task_without_a_route():
    assert StraightAhead([0.22, 2.84])(None).tolist() == pytest.approx([0.22, 0.0])
    with pytest.raises(ValueError, match="route_oracle needs a task with a route"):
        RouteOracle(gym.make(EGO_CORRIDOR_GOAL_ID, image_size=16))


@pytest.mark.parametrize("kwargs, message", [
    ({"goal_distance": (3.0, 2.0)}, "low <= high"),
    ({"goal_distance": (1.0, 2.0, 3.0)}, "a number or a (low, high) pair"),
    ({"goal_distance": -1.0}, "goal_distance must be a finite number in (0, 30]"),
    ({"goal_distance": (2.0, math.nan)}, "goal_distance must be a finite number"),
    ({"turn_clearance": -0.1}, "turn_clearance must be a finite number in [0, 4]"),
    ({"turn_clearance": 5.0}, "turn_clearance must be a finite number in [0, 4]"),
    ({"min_branches": 5}, "min_branches must be an integer in [2, 4]"),
    ({"min_branches": 1}, "min_branches must be an integer in [2, 4]"),
    ({"crossing_pedestrians": -1}, "crossing_pedestrians must be an integer in [0, 50]"),
    ({"crossing_pedestrians": 1.5}, "crossing_pedestrians must be an integer in [0, 50]"),
    ({"max_steps": 0}, "max_steps must be an integer in [1, "),
    ({"floor_plan": CORRIDOR, "goal_distance": (2.0, 8.5)}, "spawn_offset + goal_distance must be at most 9 m"),
])
def test_bad_parameters_are_one_line_errors(kwargs, message):
    with pytest.raises(ValueError) as err:
        EgoCorridorTurnGoalEnv(image_size=16, **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_plan_without_a_usable_junction_is_refused_at_reset():
    env = EgoCorridorTurnGoalEnv(image_size=16, floor_plan=CORRIDOR)
    with pytest.raises(RuntimeError, match="no route turning at a junction of >= 3 corridors"):
        env.reset(seed=1)


def test_control_config_selects_the_task():
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        default = compose(config_name="control")
        turn = compose(config_name="control", overrides=["task=turn_goal"])
    assert default.task.id == EGO_CORRIDOR_GOAL_ID and default.task.goal_distance == 1.0
    assert turn.task.id == EGO_CORRIDOR_TURN_GOAL_ID and list(turn.task.goal_distance) == [2.0, 4.0]
    assert turn.task.max_steps == 250 and "crossing_pedestrians" not in default.task


def test_control_recipe_runs_the_turn_task(tmp_path):
    out = tmp_path / "control"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "control.py"), "task=turn_goal", "references=[straight,route_oracle]",
         "runs=[]", "episodes=2", "image_size=16", f"out={out}", "progress=false", "record.enabled=false"],
        cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "control.json").read_text())
    assert report["config"]["task"]["id"] == EGO_CORRIDOR_TURN_GOAL_ID
    assert list(report["controllers"]) == ["straight", "route_oracle"]
    assert report["controllers"]["route_oracle"]["success_rate"] == 1.0
    assert report["controllers"]["straight"]["success_rate"] == 0.0
    assert f"episodes of {EGO_CORRIDOR_TURN_GOAL_ID} per controller" in (out / "control.md").read_text()
