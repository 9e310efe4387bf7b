"""EgoCorridor: the env through gymnasium and TorchRL, its camera, physics and scripted controller."""

import math

import gymnasium as gym
import numpy as np
import pytest
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

from acvg_rl.envs import EgoCorridorEnv, FloorPlan, ScriptedController  # registers acvg_rl/EgoCorridor-v0
from acvg_rl.envs.floor_plan import FACE_E, FACE_N, FACE_S, FACE_W
from acvg_rl.envs.renderer import cast_rays

# A 6 m straight corridor (y in [0.5, 1.5]) closed at both ends (x = 0.5 and x = 6.5).
CORRIDOR = FloorPlan.from_ascii([
    "##############",
    "#............#",
    "#............#",
    "##############",
])

# A corridor from the bottom (x in [3, 4]) ending in a T-junction (y in [3, 4]) with branches to -x and +x.
T_JUNCTION = [
    "###############",
    "######..#######",
    "######..#######",
    "######..#######",
    "######..#######",
    "######..#######",
    "#.............#",
    "#.............#",
    "###############",
]


def _with_marker(rows: list[str], row: int, col: int) -> FloorPlan:
    rows = list(rows)
    rows[row] = rows[row][:col] + "M" + rows[row][col + 1:]
    return FloorPlan.from_ascii(rows)


def _env(plan: FloorPlan | None = None, **kwargs) -> EgoCorridorEnv:
    return EgoCorridorEnv(floor_plan=plan, num_pedestrians=0 if plan is not None else 3, **kwargs)


def test_check_env_specs_through_torchrl_gymenv():
    env = GymEnv("acvg_rl/EgoCorridor-v0")
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["pixels"].shape == (3, 64, 64, 3)
    assert td["action"].shape == (3, 2)
    check_env_specs(GymEnv("acvg_rl/EgoCorridor-v0", image_size=(32, 48)), seed=1)


def test_registered_spaces_and_burger_limits():
    env = gym.make("acvg_rl/EgoCorridor-v0")
    assert env.observation_space.shape == (64, 64, 3) and env.observation_space.dtype == np.uint8
    np.testing.assert_allclose(env.action_space.high, [0.22, 2.84])
    np.testing.assert_allclose(env.action_space.low, [-0.22, -2.84])
    obs, info = env.reset(seed=0)
    assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8
    assert set(info) >= {"pose", "plan_seed", "collided"}
    assert env.unwrapped.dt == 0.1


@pytest.mark.parametrize("size", [32, 64, 128, (48, 80), (96, 40)])
def test_image_sizes(size):
    env = EgoCorridorEnv(image_size=size)
    obs, _ = env.reset(seed=0)
    h, w = (size, size) if isinstance(size, int) else size
    assert obs.shape == (h, w, 3) and obs.dtype == np.uint8
    assert env.step([0.1, 0.5])[0].shape == (h, w, 3)
    assert obs.std() > 10  # textured, not a flat fill


def test_image_size_over_256_refused():
    with pytest.raises(ValueError, match="256"):
        EgoCorridorEnv(image_size=300)


def test_deterministic_given_seed_and_different_across_seeds():
    def run(seed):
        env = EgoCorridorEnv()
        controller = ScriptedController(env, seed=seed)
        obs, info = env.reset(seed=seed)
        frames, actions = [obs], []
        for _ in range(40):
            actions.append(controller(obs, info))
            obs, _, _, _, info = env.step(actions[-1])
            frames.append(obs)
        return np.stack(frames), np.stack(actions)

    f1, a1 = run(7)
    f2, a2 = run(7)
    f3, _ = run(8)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(f1[0], f3[0])


def test_floor_plans_differ_by_seed_and_are_connected():
    a, b = FloorPlan.generate(0), FloorPlan.generate(1)
    assert a.walls.shape != b.walls.shape or not np.array_equal(a.walls, b.walls)
    for seed in range(5):
        plan = FloorPlan.generate(seed)
        seen, todo = {0}, [0]
        while todo:
            for j in plan.neighbours[todo.pop()]:
                if j not in seen:
                    seen.add(j)
                    todo.append(j)
        assert len(seen) == len(plan.nodes)  # every junction reachable
        assert all(not plan.is_wall(x, y) for x, y in plan.nodes)
        assert (plan.walls[0] > 0).all() and (plan.walls[-1] > 0).all()  # closed by walls


def _best_shift(before: np.ndarray, after: np.ndarray, span: int = 10) -> int:
    """The horizontal shift (pixels, + = rightward) that best maps `before` onto `after`."""
    b, a = before.astype(float), after.astype(float)
    errors = {s: np.abs(b[:, span:-span] - a[:, span + s:a.shape[1] - span + s]).mean() for s in range(-span, span + 1)}
    return min(errors, key=errors.get)


def test_turning_left_and_right_see_different_things():
    env = EgoCorridorEnv(num_pedestrians=0)
    start = env.reset(seed=3)[0]
    pose = env.pose.copy()
    left = env.step([0.0, 1.0])[0]  # 0.1 rad to the left
    env.reset(seed=3, options={"pose": pose})
    right = env.step([0.0, -1.0])[0]
    assert np.abs(left.astype(int) - right.astype(int)).mean() > 5
    # Turning left moves the scene right in the image, by about focal * tan(0.1 rad) pixels.
    expected = env.renderer.focal * math.tan(0.1)
    assert abs(_best_shift(start, left) - expected) <= 1.5
    assert abs(_best_shift(start, right) + expected) <= 1.5


def test_forward_moves_toward_the_wall_ahead():
    env = _env(CORRIDOR)
    obs, _ = env.reset(seed=0, options={"pose": (4.0, 1.0, 0.0)})  # 2.5 m from the east wall
    heights, frames = [], [obs]
    for _ in range(10):
        frames.append(env.step([0.22, 0.0])[0])
        heights.append(env.renderer.focal * env.renderer.wall_height / env.depth[32])  # wall column height, px
    assert np.all(np.diff(heights) > 0)  # the wall ahead grows in view
    assert heights[-1] > heights[0] * 1.05
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 2
    np.testing.assert_allclose(env.pose[0], 4.0 + 10 * 0.022, atol=1e-6)


def test_actions_are_clipped_to_the_limits():
    env = _env(CORRIDOR)
    env.reset(options={"pose": (2.0, 1.0, 0.0)})
    env.step([10.0, -10.0])
    clipped = env.pose.copy()
    env.reset(options={"pose": (2.0, 1.0, 0.0)})
    env.step([0.22, -2.84])
    np.testing.assert_allclose(clipped, env.pose)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])


@pytest.mark.parametrize("dt", [0.1, 1.0])
def test_collisions_never_pass_a_wall(dt):
    env = _env(CORRIDOR, dt=dt)
    env.reset(options={"pose": (5.5, 1.0, 0.3)})  # heading into the east wall, at an angle
    collided = []
    for _ in range(round(8 / dt)):
        _, _, _, _, info = env.step([0.22, 0.0])
        collided.append(info["collided"])
        assert info["pose"][0] <= 6.5 - env.robot_radius + 1e-6
        assert 0.5 + env.robot_radius - 1e-6 <= info["pose"][1] <= 1.5 - env.robot_radius + 1e-6
    assert any(collided) and collided[-1]
    np.testing.assert_allclose(info["pose"][:2], [6.5 - env.robot_radius, 1.5 - env.robot_radius], atol=0.01)
    # Random driving in a generated plan never ends inside a wall.
    env = EgoCorridorEnv(dt=dt)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(100):
        env.step(env.action_space.high * rng.uniform(-0.3, 1, size=2))
        assert not env.plan.is_wall(*env.pose[:2])
        assert not env._hits_wall(*env.pose[:2])


def test_pedestrians_are_drawn_and_hidden_behind_walls():
    env = _env(CORRIDOR)
    empty = env.reset(options={"pose": (1.0, 1.0, 0.0)})[0]
    with_ped = env.reset(options={"pose": (1.0, 1.0, 0.0), "pedestrians": [(3.0, 1.0)]})[0]
    assert (np.abs(with_ped.astype(int) - empty.astype(int)).sum(-1) > 30).sum() > 40
    assert len(env.visible_pedestrians()) == 1
    np.testing.assert_allclose(env.visible_pedestrians()[0], [2.0, 0.0], atol=1e-6)
    # Behind the robot, or past the wall: nothing drawn and not seen.
    behind = env.reset(options={"pose": (3.0, 1.0, 0.0), "pedestrians": [(1.0, 1.0), (7.5, 1.0)]})[0]
    empty_here = env.reset(options={"pose": (3.0, 1.0, 0.0)})[0]
    np.testing.assert_array_equal(behind, empty_here)


def test_pedestrians_walk_the_corridors():
    env = EgoCorridorEnv(num_pedestrians=3)
    env.reset(seed=2)
    start = env.crowd.positions.copy()
    for _ in range(20):
        env.step([0.0, 0.0])
    moved = np.linalg.norm(env.crowd.positions - start, axis=1)
    assert (moved > 0.3).all()
    assert not any(env.plan.is_wall(x, y) for x, y in env.crowd.positions)


def test_ray_caster_matches_a_fine_march():
    plan = FloorPlan.generate(4)
    rng = np.random.default_rng(0)
    free = np.argwhere(plan.walls == 0)
    for _ in range(5):
        iy, ix = free[rng.integers(len(free))]
        x, y = (ix + rng.random()) * 0.5, (iy + rng.random()) * 0.5
        angles = rng.uniform(-np.pi, np.pi, size=12).astype(np.float32)
        hits = cast_rays(plan, x, y, np.cos(angles), np.sin(angles))
        t = np.arange(0, 20, 0.001)
        for a, dist in zip(angles, hits.dist):
            walls = [plan.is_wall(x + s * np.cos(a), y + s * np.sin(a)) for s in t[:: 10]]
            coarse = t[:: 10][int(np.argmax(walls))]
            assert coarse - 0.011 <= dist <= coarse + 1e-4


def test_marker_faces_are_seen_only_from_their_side():
    plan = FloorPlan.from_ascii(["#####", "#...#", "#.M.#", "#...#", "#####"])
    assert plan.decor[2, 2] == FACE_W | FACE_E | FACE_S | FACE_N
    plan.decor[2, 2] = FACE_W  # only the west face (x = 1.0) is a doorway
    look = np.array([1.0, -1.0], dtype=np.float32)
    from_west = cast_rays(plan, 0.75, 1.25, look[:1], np.zeros(1, np.float32))
    from_east = cast_rays(plan, 1.75, 1.25, look[1:], np.zeros(1, np.float32))
    assert from_west.decor[0] == 2 and from_east.decor[0] == 0


# -- the scripted controller -------------------------------------------------------------------------------

def _drive(env, controller, steps, obs=None, info=None):
    actions, poses = [], []
    for _ in range(steps):
        actions.append(controller(obs, info))
        obs, _, _, _, info = env.step(actions[-1])
        poses.append(info["pose"])
    return np.stack(actions), np.stack(poses)


def test_controller_keeps_moving_smoothly_and_varies():
    env = EgoCorridorEnv()
    controller = ScriptedController(env, seed=0)
    obs, info = env.reset(seed=0)
    actions, poses = _drive(env, controller, 400, obs, info)
    assert actions[:, 0].mean() > 0.08  # m/s: well above standing still
    assert (actions[:, 0] > 0.03).mean() > 0.8
    steps = np.abs(np.diff(actions, axis=0))
    assert steps[:, 0].max() <= 0.05 + 1e-6 and steps[:, 1].max() <= 0.6 + 1e-6  # rate limited
    assert actions[:, 1].std() > 0.05  # it steers
    # Never constant for long: the speed keeps changing over every 3 s window.
    windows = actions[: 390, 0].reshape(-1, 30)
    assert (windows.std(axis=1) > 1e-3).all()
    assert np.linalg.norm(poses[-1, :2] - poses[0, :2]) > 1.0 or np.abs(np.diff(poses[:, :2], axis=0)).sum() > 4


def test_controller_keeps_to_the_corridor_centre():
    env = _env(CORRIDOR)
    controller = ScriptedController(env, seed=0)
    env.reset(options={"pose": (1.0, 0.75, 0.0)})  # 0.25 m right of the centre line
    _, poses = _drive(env, controller, 60)
    assert abs(poses[-1, 1] - 1.0) < 0.1


def test_controller_slows_and_stops_for_a_pedestrian_ahead():
    env = _env(CORRIDOR)
    controller = ScriptedController(env, seed=1)
    env.reset(options={"pose": (1.0, 1.0, 0.0)})
    free, _ = _drive(env, controller, 80)
    controller.reset(1)
    env.reset(options={"pose": (1.0, 1.0, 0.0), "pedestrians": [(2.6, 1.0)]})  # standing 1.6 m ahead
    blocked, poses = _drive(env, controller, 150)
    assert free[-10:, 0].mean() > 0.1
    assert blocked[-10:, 0].mean() < 0.02  # stopped
    assert blocked[:80, 0].sum() < free[:, 0].sum() * 0.8
    gap = 2.6 - poses[-1, 0]
    assert 0.35 < gap < 1.2  # stopped short of the pedestrian, not in it


@pytest.mark.parametrize("side", ["left", "right"])
def test_controller_turns_toward_the_marker_doorway(side):
    # The robot drives up the corridor (heading +y); left of it is -x. The doorway ends the wall on its side.
    plan = _with_marker(T_JUNCTION, 5, 5 if side == "left" else 8)
    env = _env(plan)
    went = []
    for seed in range(3):
        controller = ScriptedController(env, seed=seed)
        env.reset(options={"pose": (3.5, 1.0, math.pi / 2)})
        _, poses = _drive(env, controller, 260)
        went.append("left" if poses[-1, 0] < 3.0 else "right" if poses[-1, 0] > 4.0 else "none")
    assert went.count(side) >= 2, went  # it follows the cue nine times in ten


def test_controller_recovers_from_a_dead_end():
    env = _env(CORRIDOR)
    controller = ScriptedController(env, seed=0)
    env.reset(options={"pose": (6.3, 1.0, 0.0)})  # nose to the east wall
    _, poses = _drive(env, controller, 200)
    assert poses[-1, 0] < 5.0  # turned around and drove off


def test_controller_backs_off_when_stuck():
    class Glued(EgoCorridorEnv):
        """Wheels that slip: every move is blocked, though the view ahead is clear."""

        def _blocked(self, x0, y0, x, y):
            return True

    env = Glued(floor_plan=CORRIDOR, num_pedestrians=0)
    controller = ScriptedController(env, seed=0)
    env.reset(options={"pose": (1.0, 1.0, 0.0)})
    actions, _ = _drive(env, controller, 50)
    assert actions[:15, 0].min() > 0  # trying to drive on at first
    assert (actions[20:, 0] < 0).any()  # then reversing and turning to get free
    assert np.abs(actions[20:, 1]).max() > 0.5
