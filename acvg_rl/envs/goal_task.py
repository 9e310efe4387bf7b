"""EgoCorridorGoal: reach a goal shown as a picture, down the corridor graph, without touching anything."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from acvg_rl.envs.ego_corridor import EgoCorridorEnv, _Crowd, _int_in, _number_in

#: The gymnasium id of the goal task, registered by importing `acvg_rl.envs`.
EGO_CORRIDOR_GOAL_ID = "acvg_rl/EgoCorridorGoal-v0"
#: The longest route (spawn_offset + goal_distance, metres) on a generated floor plan: the width + height of
#: the largest one (15 m x 15 m); on a given `floor_plan`, its own width + height.
MAX_ROUTE_LENGTH = 30.0
MAX_GOAL_RADIUS = 5.0
MAX_STEPS = 100_000
#: A route turns at most this many junctions to reach its length (a bound on the reset's search).
_MAX_ROUTE_NODES = 1000


class NoRouteError(RuntimeError):
    """The floor plan of a reset seed has no route the task can use (a reset raises it; the next seed may)."""


class EgoCorridorGoalEnv(EgoCorridorEnv):
    """EgoCorridor with a task: drive to a goal region down the corridor graph within a step budget,
    touching no wall and no pedestrian. The goal is given as a picture (image-goal navigation).

    Each reset (seeded: the reset seed draws the floor plan, the route, the pedestrians) picks a route
    along the plan's corridor graph: node i -> neighbour j -> a random next node ... The robot starts on
    it `spawn_offset` metres past node i (inside the corridor, not in the junction), facing along it with
    a heading error drawn uniformly in [-heading_jitter, heading_jitter] (uncorrected it drives into the
    side wall: the controller must see that coming); the goal is the route point `goal_distance` metres
    further on (with `goal_distance` longer than the corridor the route turns at the junction). The
    default random pedestrians walk the corridors, and may come toward the robot.

    Observation: Dict {"frame": the camera frame, "goal": the view from the goal pose (route heading, no
    pedestrians)}, both RGB uint8 [H, W, 3]; the goal view is fixed for the episode. Action, dynamics and
    rendering as `EgoCorridorEnv`.

    Termination: `terminated` with info["success"] True when the robot's centre is within `goal_radius`
    of the goal; `terminated` with success False as soon as it touches a wall or a pedestrian (info
    "collided": a blocked move); `truncated` after `max_steps` steps. Reward: metres gained toward the
    goal (decrease of the straight-line distance), + `success_bonus` on success, - `collision_penalty`
    on a collision. info adds "success", "goal" (x, y, theta) and "goal_distance" (metres, straight line:
    privileged, for analysis; image-space controllers must not read it).

    options (reset): "pose" and "pedestrians" as `EgoCorridorEnv`; "goal" (x, y[, theta]) places the goal
    (default with a given pose: `goal_distance` straight ahead of it).

    Parameters out of range are a one-line ValueError: spawn_offset + goal_distance at most the floor plan's
    width + height (MAX_ROUTE_LENGTH m for generated plans), goal_radius in (0, MAX_GOAL_RADIUS], heading_jitter
    in [0, pi], max_steps in [1, MAX_STEPS], every number finite.
    """

    def __init__(self, image_size: int | tuple[int, int] = 64, *, goal_distance: float = 1.0,
                 goal_radius: float = 0.3, spawn_offset: float = 0.6, heading_jitter: float = 0.5,
                 max_steps: int = 80, success_bonus: float = 1.0, collision_penalty: float = 1.0,
                 **kwargs: Any) -> None:
        super().__init__(image_size=image_size, **kwargs)
        plan = self._fixed_plan
        longest = float(sum(plan.size_m)) if plan is not None else MAX_ROUTE_LENGTH
        self.goal_distance = _number_in("goal_distance", goal_distance, 0, longest, open_low=True)
        self.spawn_offset = _number_in("spawn_offset", spawn_offset, 0, longest)
        if self.spawn_offset + self.goal_distance > longest:
            raise ValueError(f"spawn_offset + goal_distance must be at most {longest:g} m (the floor plan's width + "
                             f"height), got {self.spawn_offset:g} + {self.goal_distance:g}")
        self.goal_radius = _number_in("goal_radius", goal_radius, 0, MAX_GOAL_RADIUS, open_low=True)
        self.heading_jitter = _number_in("heading_jitter", heading_jitter, 0, math.pi)
        self.max_steps = _int_in("max_steps", max_steps, 1, MAX_STEPS)
        self.success_bonus = _number_in("success_bonus", success_bonus, -1e6, 1e6)
        self.collision_penalty = _number_in("collision_penalty", collision_penalty, -1e6, 1e6)
        frame_space = self.observation_space
        self.observation_space = gym.spaces.Dict({"frame": frame_space, "goal": frame_space})
        self.goal = np.zeros(3)
        self.goal_frame = np.zeros(frame_space.shape, dtype=np.uint8)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        options = dict(options or {})
        super().reset(seed=seed, options=options)
        if options.get("pose") is None:
            pose, goal = self._draw_route()
            if self._hits_wall(pose[0], pose[1]):  # cannot happen on a corridor centre line; guard anyway
                raise RuntimeError(f"plan seed {self.plan_seed}: route start {tuple(pose)} is inside a wall")
            self.pose = pose
            self.crowd = _Crowd(self.plan, self.np_random, self.num_pedestrians, self.pose[:2])
            self._observe()
        else:
            x, y, theta = (float(a) for a in self.pose)
            goal = (x + self.goal_distance * math.cos(theta), y + self.goal_distance * math.sin(theta), theta)
        goal = options.get("goal", goal)
        self.goal = np.array([*goal[:2], goal[2] if len(goal) > 2 else self.pose[2]], dtype=np.float64)
        self.goal_frame, _ = self.renderer.render(self.plan, *self.goal)
        self.steps, self.success = 0, False
        self._distance = self._goal_distance()
        self._to_go = self._distance_to_go()
        return self._obs(), self._task_info()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        _, _, _, _, _ = super().step(action)
        self.steps += 1
        distance, to_go = self._goal_distance(), self._distance_to_go()
        reward = self._to_go - to_go
        self._distance, self._to_go = distance, to_go
        self.success = distance <= self.goal_radius and not self.collided
        if self.success:
            reward += self.success_bonus
        if self.collided:
            reward -= self.collision_penalty
        terminated = self.success or self.collided
        truncated = not terminated and self.steps >= self.max_steps
        return self._obs(), float(reward), terminated, truncated, self._task_info()

    # -- internals -----------------------------------------------------------------------------------------
    def _obs(self) -> dict[str, np.ndarray]:
        return {"frame": self.frame, "goal": self.goal_frame}

    def _task_info(self) -> dict[str, Any]:
        # numpy scalars (they have a dtype), so TorchRL's info dict readers can copy them
        info = self._info()
        return {**info, "collided": np.bool_(info["collided"]), "plan_seed": np.int64(info["plan_seed"]),
                "success": np.bool_(self.success), "goal": self.goal.astype(np.float32),
                "goal_distance": np.float64(self._distance)}

    def _goal_distance(self) -> float:
        return math.hypot(self.pose[0] - self.goal[0], self.pose[1] - self.goal[1])

    def _distance_to_go(self) -> float:
        """The distance the reward measures progress by: here the straight line to the goal."""
        return self._goal_distance()

    def _draw_route(self) -> tuple[np.ndarray, tuple[float, float, float]]:
        """(start pose, goal pose) on a random route along the corridor graph, from `self.np_random`."""
        plan, rng = self.plan, self.np_random
        usable = [i for i in range(len(plan.nodes)) if plan.neighbours[i]]
        if not usable:
            raise NoRouteError(f"plan seed {self.plan_seed}: the floor plan has no corridor to route along")
        route = [usable[int(rng.integers(len(usable)))]]
        route.append(plan.neighbours[route[0]][int(rng.integers(len(plan.neighbours[route[0]])))])
        length = float(np.linalg.norm(plan.nodes[route[1]] - plan.nodes[route[0]]))
        needed = self.spawn_offset + self.goal_distance
        while length < needed + 1e-6:  # extend at the junction, never straight back when avoidable
            if len(route) > _MAX_ROUTE_NODES:
                raise NoRouteError(f"plan seed {self.plan_seed}: no route of {needed:g} m within {_MAX_ROUTE_NODES} "
                                   f"corridors (its corridors have no length?)")
            here, prev = route[-1], route[-2]
            options = [j for j in plan.neighbours[here] if j != prev] or plan.neighbours[here]
            route.append(options[int(rng.integers(len(options)))])
            length += float(np.linalg.norm(plan.nodes[route[-1]] - plan.nodes[route[-2]]))
        points = plan.nodes[route].astype(np.float64)
        x, y, theta = _along(points, self.spawn_offset)
        theta += float(rng.uniform(-self.heading_jitter, self.heading_jitter))
        return np.array([x, y, (theta + math.pi) % (2 * math.pi) - math.pi]), _along(points, needed)


def _along(points: np.ndarray, s: float) -> tuple[float, float, float]:
    """The point at arc length `s` along the polyline `points` [n, 2], with the heading of its segment."""
    last = len(points) - 2
    for k, (a, b) in enumerate(zip(points[:-1], points[1:])):
        seg = float(np.linalg.norm(b - a))
        if s <= seg or k == last:
            f = min(s, seg) / seg if seg > 0 else 0.0
            p = a + f * (b - a)
            return float(p[0]), float(p[1]), math.atan2(b[1] - a[1], b[0] - a[0])
        s -= seg
    raise ValueError("a route needs at least two points")
