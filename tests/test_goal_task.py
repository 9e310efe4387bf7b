"""EgoCorridorGoal-v0: the image-goal task's route, success, collision and step budget, seeded."""

import math

import gymnasium as gym
import numpy as np
import pytest
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

from acvg_rl.envs import EGO_CORRIDOR_GOAL_ID, EgoCorridorGoalEnv, FloorPlan

# A 6 m straight corridor (y in [0.5, 1.5]) closed at both ends (x = 0.5 and x = 6.5).
CORRIDOR = FloorPlan.from_ascii([
    "##############",
    "#............#",
    "#............#",
    "##############",
])


def _corridor_env(**kwargs) -> EgoCorridorGoalEnv:
    return EgoCorridorGoalEnv(image_size=16, floor_plan=CORRIDOR, num_pedestrians=0, **kwargs)


def test_registered_and_valid_through_torchrl_gymenv():
    env = gym.make(EGO_CORRIDOR_GOAL_ID, image_size=32)
    assert set(env.observation_space.spaces) == {"frame", "goal"}
    assert env.observation_space["goal"].shape == (32, 32, 3)
    check_env_specs(GymEnv(EGO_CORRIDOR_GOAL_ID, image_size=32), seed=3)


def test_same_seed_same_episode_other_seed_other_plan():
    env = EgoCorridorGoalEnv(image_size=24)
    a, info_a = env.reset(seed=7)
    actions = [np.array([0.2, 0.3 * math.sin(t)], dtype=np.float32) for t in range(5)]
    frames_a = [env.step(u)[0]["frame"] for u in actions]
    b, info_b = env.reset(seed=7)
    frames_b = [env.step(u)[0]["frame"] for u in actions]
    np.testing.assert_array_equal(a["goal"], b["goal"])
    np.testing.assert_array_equal(np.stack(frames_a), np.stack(frames_b))
    np.testing.assert_array_equal(info_a["goal"], info_b["goal"])
    _, info_c = env.reset(seed=9)
    assert info_c["plan_seed"] == 9 and not np.array_equal(info_c["goal"], info_a["goal"])


@pytest.mark.parametrize("seed", [1, 3, 5, 7, 11])
def test_route_start_and_goal_on_the_corridor_graph(seed):
    # Corridors between junctions are >= 2.5 m, so start (0.6 m past a node) and goal (1.0 m further)
    # lie on one corridor: with no heading error the robot faces the goal, exactly 1.0 m away.
    env = EgoCorridorGoalEnv(image_size=16, heading_jitter=0.0)
    _, info = env.reset(seed=seed)
    x, y, theta = info["pose"]
    gx, gy, gtheta = info["goal"]
    assert math.hypot(gx - x, gy - y) == pytest.approx(1.0, abs=1e-4)
    assert math.atan2(gy - y, gx - x) == pytest.approx(theta, abs=1e-4)
    assert gtheta == pytest.approx(theta, abs=1e-4)
    assert not env.plan.is_wall(gx, gy) and not env._hits_wall(x, y)
    nodes = env.plan.nodes
    assert np.min(np.hypot(nodes[:, 0] - x, nodes[:, 1] - y)) == pytest.approx(0.6, abs=1e-4)


def test_heading_error_is_within_the_jitter():
    env = EgoCorridorGoalEnv(image_size=16, heading_jitter=0.5)
    errors = []
    for seed in range(1, 30, 2):
        _, info = env.reset(seed=seed)
        x, y, theta = info["pose"]
        gx, gy, _ = info["goal"]
        errors.append((theta - math.atan2(gy - y, gx - x) + math.pi) % (2 * math.pi) - math.pi)
    assert max(abs(e) for e in errors) <= 0.5 + 1e-5 and np.std(errors) > 0.1


def test_success_when_the_goal_region_is_reached():
    env = _corridor_env(goal_radius=0.3)
    obs, info = env.reset(options={"pose": (1.0, 1.0, 0.0), "goal": (1.5, 1.0)})
    assert info["goal_distance"] == pytest.approx(0.5)
    total = 0.0
    for step in range(1, 20):
        obs, reward, terminated, truncated, info = env.step(np.array([0.22, 0.0], dtype=np.float32))
        total += reward
        if terminated or truncated:
            break
    # 0.022 m a step: the distance 0.5 - 0.022 n first drops to <= 0.3 at n = 10.
    assert (step, terminated, truncated, info["success"], info["collided"]) == (10, True, False, True, False)
    assert total == pytest.approx(0.22 + 1.0, abs=1e-4)  # metres gained + the success bonus


def test_touching_a_wall_ends_the_episode_as_a_failure():
    env = _corridor_env()
    env.reset(options={"pose": (0.75, 1.0, math.pi), "goal": (3.0, 1.0)})  # facing the end wall at x = 0.5
    for step in range(1, 20):
        _, reward, terminated, truncated, info = env.step(np.array([0.22, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    # Contact at x = 0.5 + 0.12 (robot radius): 0.13 m away, 0.022 m a step -> blocked on step 6.
    assert (step, terminated, info["success"], info["collided"]) == (6, True, False, True)
    assert reward < -0.9  # the collision penalty


def test_step_budget_truncates():
    env = _corridor_env(max_steps=7)
    env.reset(options={"pose": (2.0, 1.0, 0.0)})
    for step in range(1, 20):
        _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        if terminated or truncated:
            break
    assert (step, terminated, truncated, info["success"]) == (7, False, True, False)


def test_goal_view_is_rendered_from_the_goal_pose_without_pedestrians():
    env = EgoCorridorGoalEnv(image_size=24, floor_plan=CORRIDOR, num_pedestrians=0)
    obs, _ = env.reset(options={"pose": (1.0, 1.0, 0.0), "goal": (3.0, 1.0, 0.0),
                                "pedestrians": [(3.6, 1.0)]})
    expected, _ = env.renderer.render(CORRIDOR, 3.0, 1.0, 0.0)
    np.testing.assert_array_equal(obs["goal"], expected)


@pytest.mark.parametrize("kwargs", [{"goal_radius": 0.0}, {"goal_distance": -1.0}, {"max_steps": 0},
                                    {"heading_jitter": -0.1}])
def test_bad_task_options(kwargs):
    with pytest.raises(ValueError):
        EgoCorridorGoalEnv(image_size=16, **kwargs)
