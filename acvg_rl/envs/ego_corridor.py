"""EgoCorridor: a Turtlebot3-like unicycle robot seen through its own camera in a seeded indoor floor plan."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from acvg_rl.envs.floor_plan import FloorPlan
from acvg_rl.envs.renderer import RayHits, Renderer, Sprite, cast_rays

#: Turtlebot3 Burger limits: forward velocity (m/s) and turn rate (rad/s).
MAX_LINEAR_VELOCITY = 0.22
MAX_ANGULAR_VELOCITY = 2.84

_PEDESTRIAN_RADIUS = 0.2
_PEDESTRIAN_SPEED = (0.25, 0.4)  # m/s: slow walkers, so a 0.22 m/s robot meets them often
_YIELD_DISTANCE = 0.75  # a pedestrian turns back when the robot is this close ahead of them


class _Crowd:
    """Pedestrians walking the plan's corridor graph node to node, keeping to one side of the corridor."""

    def __init__(self, plan: FloorPlan, rng: np.random.Generator, count: int, avoid: np.ndarray,
                 placed: Sequence[Sequence[float]] = ()) -> None:
        self.plan = plan
        base, target, prev, speed = [], [], [], []
        for p in placed:  # (x, y[, speed]): a pedestrian put there by the caller; speed 0 stands still
            base.append((float(p[0]), float(p[1])))
            speed.append(float(p[2]) if len(p) > 2 else 0.0)
            near = int(np.argmin(np.linalg.norm(plan.nodes - base[-1], axis=1))) if len(plan.nodes) else -1
            target.append(near)
            prev.append(near)
        usable = [i for i in range(len(plan.nodes)) if plan.neighbours[i]]
        far = [i for i in usable if np.linalg.norm(plan.nodes[i] - avoid) > 2.0] or usable
        for _ in range(count if far else 0):
            i = far[int(rng.integers(len(far)))]
            j = plan.neighbours[i][int(rng.integers(len(plan.neighbours[i])))]
            t = rng.uniform(0, 1)
            base.append(tuple(plan.nodes[i] * (1 - t) + plan.nodes[j] * t))
            target.append(j)
            prev.append(i)
            speed.append(rng.uniform(*_PEDESTRIAN_SPEED))
        n = len(base)
        self.base = np.array(base, dtype=np.float64).reshape(n, 2)  # on the corridor centre line
        self.target, self.prev = np.array(target, dtype=int), np.array(prev, dtype=int)
        self.speed = np.array(speed)
        self.offset = rng.uniform(0.1, 0.2, size=n)  # keep right by this much (metres)
        self.phase = rng.uniform(0, 2 * np.pi, size=n)
        self.colours = np.stack([
            rng.uniform(30, 230, size=(n, 3)),  # shirt
            rng.uniform(20, 90, size=(n, 3)),  # trousers
            np.tile([[224.0, 172.0, 140.0]], (n, 1)) * rng.uniform(0.55, 1.0, size=(n, 1)),  # skin
        ], axis=1).astype(np.float32)
        self.positions = self.base.copy()
        self._update_positions()

    def __len__(self) -> int:
        return len(self.base)

    def _direction(self, i: int) -> np.ndarray:
        if self.target[i] < 0:
            return np.zeros(2)
        d = self.plan.nodes[self.target[i]] - self.base[i]
        norm = np.linalg.norm(d)
        return d / norm if norm > 1e-6 else np.zeros(2)

    def _update_positions(self) -> None:
        for i in range(len(self)):
            dx, dy = self._direction(i)
            self.positions[i] = self.base[i] + self.offset[i] * np.array([dy, -dx])  # right of the heading

    def step(self, dt: float, robot: np.ndarray, rng: np.random.Generator) -> None:
        for i in range(len(self)):
            if self.speed[i] <= 0 or self.target[i] < 0:
                continue
            heading = self._direction(i)
            to_robot = robot - self.positions[i]
            if np.linalg.norm(to_robot) < _YIELD_DISTANCE and to_robot @ heading > 0:
                self.target[i], self.prev[i] = self.prev[i], self.target[i]  # give way: walk back
                heading = self._direction(i)
            step = self.speed[i] * dt
            goal = self.plan.nodes[self.target[i]]
            left = np.linalg.norm(goal - self.base[i])
            if left <= step:
                self.base[i] = goal
                options = [j for j in self.plan.neighbours[self.target[i]] if j != self.prev[i]]
                options = options or self.plan.neighbours[self.target[i]]
                self.prev[i], self.target[i] = self.target[i], options[int(rng.integers(len(options)))]
            else:
                self.base[i] = self.base[i] + heading * step
            self.phase[i] += 2 * np.pi * 1.6 * step  # about 1.6 strides per metre
        self._update_positions()

    def sprites(self) -> list[Sprite]:
        return [Sprite(float(px), float(py), float(ph), c)
                for (px, py), ph, c in zip(self.positions, self.phase, self.colours)]


class EgoCorridorEnv(gym.Env):
    """A first-person robot camera in corridors and rooms generated from the seed.

    Action: Box [v, w] (m/s, rad/s) within the Turtlebot3 Burger limits (0.22, 2.84), unicycle kinematics
    over `dt` seconds; walls (and pedestrians) block the robot, which slides along them. Observation: the
    RGB uint8 [H, W, 3] camera frame. Reward: metres driven forward. A new floor plan is drawn at each reset,
    from the reset seed when given. `info` carries the pose, the plan seed and whether the robot collided.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, image_size: int | tuple[int, int] = 64, dt: float = 0.1, fov_deg: float = 80.0,
                 num_pedestrians: int = 3, floor_plan: FloorPlan | None = None, robot_radius: float = 0.12,
                 camera_height: float = 0.3, wall_height: float = 1.2, render_mode: str | None = "rgb_array") -> None:
        size = (image_size, image_size) if isinstance(image_size, int) else tuple(int(s) for s in image_size)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if dt <= 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.renderer = Renderer(size, fov_deg=fov_deg, camera_height=camera_height, wall_height=wall_height)
        self.image_size = size
        self.dt = float(dt)
        self.num_pedestrians = int(num_pedestrians)
        self.robot_radius = float(robot_radius)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.dt}
        self._fixed_plan = floor_plan
        self.observation_space = gym.spaces.Box(0, 255, shape=(*size, 3), dtype=np.uint8)
        limit = np.array([MAX_LINEAR_VELOCITY, MAX_ANGULAR_VELOCITY], dtype=np.float32)
        self.action_space = gym.spaces.Box(-limit, limit, dtype=np.float32)
        self.plan: FloorPlan | None = None
        self.pose = np.zeros(3)
        self.frame = np.zeros((*size, 3), dtype=np.uint8)
        self.depth = np.zeros(size[1], dtype=np.float32)

    # -- gymnasium API -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a plan (from `seed` when given), spawn the robot and the pedestrians.

        options: "pose" (x, y, theta) places the robot; "pedestrians" [(x, y[, speed])] places pedestrians
        (speed 0, the default, stands still) instead of the random ones.
        """
        super().reset(seed=seed)
        options = options or {}
        plan_seed = int(seed) if seed is not None else int(self.np_random.integers(2 ** 31))
        self.plan = self._fixed_plan if self._fixed_plan is not None else FloorPlan.generate(plan_seed)
        self.plan_seed = plan_seed
        pose = options.get("pose")
        self.pose = np.array(pose if pose is not None else self.plan.spawn_pose(self.np_random), dtype=np.float64)
        placed = options.get("pedestrians")
        self.crowd = _Crowd(self.plan, self.np_random, 0 if placed is not None else self.num_pedestrians,
                            self.pose[:2], placed or ())
        self.collided = False
        self.steps = 0
        self._observe()
        return self.frame, self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        v, w = np.clip(np.asarray(action, dtype=np.float32).reshape(2), self.action_space.low, self.action_space.high)
        x0, y0, theta0 = self.pose
        self.collided = self._move(float(v), float(w))
        self.crowd.step(self.dt, self.pose[:2], self.np_random)
        self.steps += 1
        self._observe()
        forward = (self.pose[0] - x0) * np.cos(theta0) + (self.pose[1] - y0) * np.sin(theta0)
        return self.frame, float(forward), False, False, self._info()

    def render(self) -> np.ndarray | None:
        return self.frame.copy() if self.render_mode == "rgb_array" else None

    # -- what the camera sees (for scripted controllers) ---------------------------------------------------
    def scan(self, num_rays: int) -> tuple[np.ndarray, RayHits]:
        """Cast `num_rays` rays across the camera's field of view: (angles, hits), angles left positive."""
        half = np.arctan(self.renderer.col_tan[0])
        angles = np.linspace(half, -half, num_rays, dtype=np.float32)
        theta = self.pose[2] + angles
        return angles, self._cast(theta)

    def visible_pedestrians(self) -> np.ndarray:
        """[k, 2] (forward depth, lateral offset, left positive) in metres of the pedestrians in view,
        nearest first; a pedestrian hidden behind a wall is not seen."""
        if len(self.crowd) == 0:
            return np.zeros((0, 2))
        x, y, theta = self.pose
        c, s = np.cos(theta), np.sin(theta)
        rel = self.crowd.positions - (x, y)
        z = rel @ (c, s)
        lat = rel @ (-s, c)
        tan = lat / np.maximum(z, 1e-6)
        half = self.renderer.col_tan[0]
        seen = (z > 0.15) & (np.abs(tan) < half + self.renderer.pedestrian_width / 2 / np.maximum(z, 1e-6))
        if not seen.any():
            return np.zeros((0, 2))
        # Occlusion: compare with the wall depth in the pedestrian's direction.
        d = np.arctan2(lat[seen], z[seen]) + theta
        walls = self._cast(d).dist
        out = np.stack([z[seen], lat[seen]], axis=1)[np.hypot(z[seen], lat[seen]) < walls]
        return out[np.argsort(out[:, 0])]

    # -- internals -----------------------------------------------------------------------------------------
    def _observe(self) -> None:
        x, y, theta = self.pose
        self.frame, self.depth = self.renderer.render(self.plan, x, y, theta, self.crowd.sprites())

    def _cast(self, directions: np.ndarray) -> RayHits:
        return cast_rays(self.plan, self.pose[0], self.pose[1], np.cos(directions).astype(np.float32),
                         np.sin(directions).astype(np.float32))

    def _info(self) -> dict[str, Any]:
        return {"pose": self.pose.astype(np.float32), "plan_seed": self.plan_seed, "collided": self.collided}

    def _move(self, v: float, w: float) -> bool:
        """Integrate the unicycle in sub-steps short enough that the robot cannot tunnel through a wall;
        a blocked sub-step slides along whichever axis is free. Returns whether anything blocked it."""
        n = max(1, int(np.ceil(abs(v) * self.dt / (0.25 * self.robot_radius))))
        h = self.dt / n
        x, y, theta = self.pose
        blocked = False
        for _ in range(n):
            mid = theta + 0.5 * w * h  # midpoint heading: exact enough for a short arc
            nx, ny = x + v * h * np.cos(mid), y + v * h * np.sin(mid)
            if not self._blocked(x, y, nx, ny):
                x, y = nx, ny
            else:
                blocked = True
                if not self._blocked(x, y, nx, y):
                    x = nx
                elif not self._blocked(x, y, x, ny):
                    y = ny
            theta += w * h
        self.pose = np.array([x, y, (theta + np.pi) % (2 * np.pi) - np.pi])
        return blocked

    def _blocked(self, x0: float, y0: float, x: float, y: float) -> bool:
        """Whether moving (x0, y0) -> (x, y) hits a wall, or closes in on a pedestrian already too near
        (pedestrians walk into the robot too: it must still be able to back away)."""
        r, cs = self.robot_radius, self.plan.cell_size
        rows, cols = self.plan.walls.shape
        for iy in range(int(np.floor((y - r) / cs)), int(np.floor((y + r) / cs)) + 1):
            for ix in range(int(np.floor((x - r) / cs)), int(np.floor((x + r) / cs)) + 1):
                if 0 <= ix < cols and 0 <= iy < rows and not self.plan.walls[iy, ix]:
                    continue
                # Distance from the centre to the nearest point of this wall (or outside) cell.
                qx = min(max(x, ix * cs), (ix + 1) * cs)
                qy = min(max(y, iy * cs), (iy + 1) * cs)
                if (qx - x) ** 2 + (qy - y) ** 2 < r * r:
                    return True
        if len(self.crowd):
            new = ((self.crowd.positions - (x, y)) ** 2).sum(1)
            old = ((self.crowd.positions - (x0, y0)) ** 2).sum(1)
            return bool(((new < (r + _PEDESTRIAN_RADIUS) ** 2) & (new < old)).any())
        return False
