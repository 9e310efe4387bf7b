"""EgoCorridorTurnGoal: reach a goal out of sight around a junction, 2-4 m along the corridor graph, while
pedestrians cross the junction."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from acvg_rl.envs.ego_corridor import (_PEDESTRIAN_SPEED, MAX_LINEAR_VELOCITY, MAX_PEDESTRIANS, _Crowd, _int_in,
                                       _number_in)
from acvg_rl.envs.floor_plan import FloorPlan
from acvg_rl.envs.goal_task import MAX_ROUTE_LENGTH, EgoCorridorGoalEnv, NoRouteError, _along

#: The gymnasium id of the turn task, registered by importing `acvg_rl.envs`.
EGO_CORRIDOR_TURN_GOAL_ID = "acvg_rl/EgoCorridorTurnGoal-v0"

_ROUTE_ATTEMPTS = 500  # random routes tried per reset before a plan is declared unusable
_JUNCTION_HALF_WIDTH = 0.5  # metres from a node to its junction's edge: the start lies in the corridor beyond
_SIGHT_STEP = 0.02  # metres between the wall probes of a line of sight
_CROSSING_TIMING = (0.7, 1.3)  # crossing walkers reach the junction at this share of a full-speed robot's time


def line_of_sight(plan: FloorPlan, a: Sequence[float], b: Sequence[float]) -> bool:
    """Whether the straight segment between points `a` and `b` (metres) crosses no wall cell."""
    (ax, ay), (bx, by) = (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))
    n = max(1, math.ceil(math.hypot(bx - ax, by - ay) / _SIGHT_STEP))
    return not any(plan.is_wall(ax + (bx - ax) * k / n, ay + (by - ay) * k / n) for k in range(n + 1))


class EgoCorridorTurnGoalEnv(EgoCorridorGoalEnv):
    """EgoCorridorGoal with the goal out of sight around a junction: the robot must take the right branch.

    Each reset (seeded) draws a route along the plan's corridor graph: the robot starts on the corridor
    i -> j facing j (heading error uniform in +-`heading_jitter`); at node j, a junction of at least
    `min_branches` corridors, the route turns 90 degrees into one of its side branches, chosen at random;
    the goal is the route point `goal_distance` metres from the start along the route (a number, or a
    (low, high) range drawn uniformly per episode), `turn_clearance` metres or more past j's centre, so it
    lies in the branch and not in the junction. The start is `spawn_offset` metres past node i, or nearer
    j where the corridor is too long for the goal to lie that far past the turn (but outside the junction).
    A route is kept only if no point of the goal region (radius `goal_radius`) can be seen from the start
    position in any heading: walls hide it. Driving straight never reaches the goal; a driver blind to it
    takes the right branch by luck.

    Pedestrians: `num_pedestrians` random walkers (as `EgoCorridorEnv`), plus `crossing_pedestrians`
    walkers on j's other branches (on the goal branch where j has no other) heading into j, timed to
    reach it about when a full-speed robot does; from there each walks on along a random corridor, across
    the route or along it.

    Observation, action, rendering and termination as `EgoCorridorGoalEnv` (success within `goal_radius`,
    failure on the first touch, truncation after `max_steps`). Reward as `EgoCorridorGoalEnv`'s, but the metres
    gained along the route: the decrease of the route's length left from the robot's nearest point on it
    (`distance_to_go`), so that driving at the wall between the robot and the goal earns nothing. info
    adds "route_distance", that length (privileged, as "goal_distance"). Privileged attributes, for
    analysis and oracles (image-space controllers must not read them): `route` [n, 2], the polyline
    from the start to the goal (start, junction centres, goal), and `turn_node`, the index of j.

    options (reset): as `EgoCorridorGoalEnv`; with "pose" the route is the straight segment from the pose
    to the goal (default: `goal_distance`, its low end for a range, straight ahead); "pedestrians" replaces
    all walkers (random and crossing) as in `EgoCorridorEnv`.
    """

    def __init__(self, image_size: int | tuple[int, int] = 64, *,
                 goal_distance: float | Sequence[float] = (2.0, 4.0), turn_clearance: float = 0.8,
                 min_branches: int = 3, crossing_pedestrians: int = 2, max_steps: int = 250,
                 **kwargs: Any) -> None:
        low, high = _distance_range(goal_distance)
        super().__init__(image_size=image_size, goal_distance=low, max_steps=max_steps, **kwargs)
        plan = self._fixed_plan
        longest = float(sum(plan.size_m)) if plan is not None else MAX_ROUTE_LENGTH
        if self.spawn_offset + high > longest:
            raise ValueError(f"spawn_offset + goal_distance must be at most {longest:g} m (the floor plan's width + "
                             f"height), got {self.spawn_offset:g} + {high:g}")
        self.turn_clearance = _number_in("turn_clearance", turn_clearance, 0, high)
        self.min_branches = _int_in("min_branches", min_branches, 2, 4)
        self.crossing_pedestrians = _int_in("crossing_pedestrians", crossing_pedestrians, 0, MAX_PEDESTRIANS)
        self.goal_distance_range = (low, high)
        self.route = np.zeros((2, 2))
        self.turn_node = -1

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        options = dict(options or {})
        self._crossing: list[tuple[float, float, float, int, int]] = []
        obs, info = super().reset(seed=seed, options=options)
        if options.get("pose") is not None:
            self.route, self.turn_node = np.stack([self.pose[:2], self.goal[:2]]), -1
        else:
            placed = options.get("pedestrians")
            crossing = self._crossing if placed is None else []
            self.crowd = _Crowd(self.plan, self.np_random, self.num_pedestrians if placed is None else 0,
                                self.pose[:2], placed if placed is not None else [p[:3] for p in crossing])
            for n, (*_, target, came_from) in enumerate(crossing):  # walking into the junction
                self.crowd.target[n], self.crowd.prev[n] = target, came_from
            self.crowd._update_positions()
            self._observe()
            obs = self._obs()
        return obs, info

    def distance_to_go(self, position: Sequence[float] | None = None) -> float:
        """The route's length from the point on it nearest to `position` (x, y; default the robot's) to the
        goal, plus the distance from `position` to that point (metres)."""
        p = np.asarray(self.pose[:2] if position is None else position[:2], dtype=np.float64)
        return route_distance_to_go(self.route, p)

    def goal_in_sight(self, position: Sequence[float] | None = None) -> bool:
        """Whether any of the goal region's centre and eight rim points has a clear line of sight from
        `position` (x, y; default the robot's), whatever the heading."""
        x, y = (float(a) for a in (self.pose[:2] if position is None else position[:2]))
        gx, gy = float(self.goal[0]), float(self.goal[1])
        rim = [(gx + self.goal_radius * math.cos(a), gy + self.goal_radius * math.sin(a))
               for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
        return any(line_of_sight(self.plan, (x, y), p) for p in [(gx, gy), *rim])

    # -- internals -----------------------------------------------------------------------------------------
    def _distance_to_go(self) -> float:
        return self.distance_to_go()

    def _task_info(self) -> dict[str, Any]:
        return {**super()._task_info(), "route_distance": np.float64(self._to_go)}

    def _draw_route(self) -> tuple[np.ndarray, tuple[float, float, float]]:
        """(start pose, goal pose) on a random route turning at a junction, the goal hidden from the start;
        also sets `route`, `turn_node` and the crossing walkers, all from `self.np_random`."""
        plan, rng = self.plan, self.np_random
        usable = [i for i in range(len(plan.nodes)) if plan.neighbours[i]]
        low, high = self.goal_distance_range
        for _ in range(_ROUTE_ATTEMPTS if usable else 0):
            i = usable[int(rng.integers(len(usable)))]
            j = plan.neighbours[i][int(rng.integers(len(plan.neighbours[i])))]
            if len(plan.neighbours[j]) < self.min_branches:
                continue
            sides = [k for k in plan.neighbours[j] if abs(_cos(plan, i, j, k)) < 0.5]
            distance = float(rng.uniform(low, high))
            # the start's distance before j: spawn_offset past i, or anywhere nearer j (outside the junction)
            # where that leaves the goal less than turn_clearance past the turn
            to_turn = _length(plan, i, j) - self.spawn_offset
            if to_turn > distance - self.turn_clearance:
                to_turn = float(rng.uniform(_JUNCTION_HALF_WIDTH, distance - self.turn_clearance))
            if not sides or to_turn <= _JUNCTION_HALF_WIDTH:
                continue
            k = sides[int(rng.integers(len(sides)))]
            route = [i, j, k]
            start = _length(plan, i, j) - to_turn
            length = _length(plan, i, j) + _length(plan, j, k)
            while length < start + distance + 1e-6:  # past k: on, never straight back if avoidable
                here, prev = route[-1], route[-2]
                options = [m for m in plan.neighbours[here] if m != prev] or plan.neighbours[here]
                route.append(options[int(rng.integers(len(options)))])
                length += _length(plan, route[-2], route[-1])
            points = plan.nodes[route].astype(np.float64)
            x, y, theta = _along(points, start)
            goal = _along(points, start + distance)
            self.goal = np.array(goal)
            if self.goal_in_sight((x, y)):
                continue
            theta += float(rng.uniform(-self.heading_jitter, self.heading_jitter))
            passed = [n for n in range(1, len(route)) if start < _length_to(points, n) < start + distance]
            self.route = np.array([(x, y), *points[passed], goal[:2]])
            self.turn_node = j
            self._crossing = self._draw_crossing(i, j, k, to_turn)
            return np.array([x, y, (theta + math.pi) % (2 * math.pi) - math.pi]), goal
        raise NoRouteError(f"plan seed {self.plan_seed}: no route turning at a junction of >= {self.min_branches} "
                           f"corridors with a hidden goal {low}-{high} m away in {_ROUTE_ATTEMPTS} tries")

    def _draw_crossing(self, i: int, j: int, k: int, to_turn: float) -> list[tuple[float, float, float, int, int]]:
        """(x, y, speed, target node j, the branch's far node) of each crossing walker."""
        plan, rng = self.plan, self.np_random
        branches = [m for m in plan.neighbours[j] if m not in (i, k)] or [k]
        walkers = []
        for _ in range(self.crossing_pedestrians):
            m = branches[int(rng.integers(len(branches)))]
            speed = float(rng.uniform(*_PEDESTRIAN_SPEED))
            arrive = float(rng.uniform(*_CROSSING_TIMING)) * to_turn / MAX_LINEAR_VELOCITY
            u = min(speed * arrive, _length(plan, j, m) - 0.3) / _length(plan, j, m)
            (xj, yj), (xm, ym) = plan.nodes[j], plan.nodes[m]
            walkers.append((float(xj + u * (xm - xj)), float(yj + u * (ym - yj)), speed, j, m))
        return walkers


def _distance_range(goal_distance: float | Sequence[float]) -> tuple[float, float]:
    """goal_distance as (low, high): a number fixes it, a pair is a range."""
    values = [goal_distance] if np.isscalar(goal_distance) else list(goal_distance)
    if len(values) not in (1, 2):
        raise ValueError(f"goal_distance must be a number or a (low, high) pair, got {goal_distance!r}")
    low, high = (_number_in("goal_distance", v, 0, MAX_ROUTE_LENGTH, open_low=True) for v in (values[0], values[-1]))
    if low > high:
        raise ValueError(f"goal_distance (low, high) must have low <= high, got {goal_distance!r}")
    return low, high


def route_distance_to_go(route: np.ndarray, position: np.ndarray) -> float:
    """Along the polyline `route` [n, 2]: the length from the point nearest to `position` to its end, plus the
    distance from `position` to that point."""
    best = math.inf
    ends = np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1)[::-1])[::-1]  # length from each vertex on
    for n in range(len(route) - 1):
        a, b = route[n], route[n + 1]
        seg = b - a
        length = float(np.linalg.norm(seg))
        u = 0.0 if length == 0 else float(np.clip(np.dot(position - a, seg) / length ** 2, 0.0, 1.0))
        nearest = a + u * seg
        left = (1 - u) * length + (float(ends[n + 1]) if n + 1 < len(ends) else 0.0)
        gap = float(np.linalg.norm(position - nearest))
        if gap < best - 1e-12:
            best, value = gap, left + gap
    return value


def _length(plan: FloorPlan, a: int, b: int) -> float:
    return float(np.linalg.norm(plan.nodes[b] - plan.nodes[a]))


def _length_to(points: np.ndarray, n: int) -> float:
    """Arc length from points[0] to points[n] along the polyline."""
    return float(np.linalg.norm(np.diff(points[:n + 1], axis=0), axis=1).sum())


def _cos(plan: FloorPlan, i: int, j: int, k: int) -> float:
    """Cosine of the angle between the corridors i -> j and j -> k."""
    u, v = plan.nodes[j] - plan.nodes[i], plan.nodes[k] - plan.nodes[j]
    return float(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)))
