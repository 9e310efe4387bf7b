"""A scripted driver for EgoCorridor whose decisions come from what its camera sees."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np

from acvg_rl.envs.floor_plan import DECOR_MARKER

_OPEN = 1.0  # metres of lateral free space beyond which a side counts as an opening (corridors are 1 m wide)
_CUE_MEMORY = 2.5  # metres a seen marker doorway is remembered for the next junction decision


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class ScriptedController:
    """A policy `(obs, info) -> [v, w]` (raw m/s, rad/s) for `env`, an `EgoCorridorEnv` or a gymnasium
    wrapper of one, seeded by its own RNG (`reset(seed)` per episode).

    It reads the columns of the frame the env just rendered (wall distance and what was hit, see
    `EgoCorridorEnv.view`) and the pedestrians visible in it: it keeps to the corridor's centre from the
    left/right wall distances, slows and stops for a pedestrian ahead, and at a junction (an opening seen on
    a side, or a wall ahead) turns toward the side of the yellow marker doorway it saw on the way (nine
    times in ten), else picks an open way at random; blocked with nothing open, it turns on the spot.
    Odometry (the privileged pose) only tracks distance driven, heading errors and being stuck. Commands
    are low-pass filtered and rate limited, with a slow random speed modulation, so they change smoothly
    but are never constant for long.
    """

    def __init__(self, env: gym.Env, seed: int | None = None, cruise_speed: float = 0.2) -> None:
        self.env = env
        self.cruise_speed = float(cruise_speed)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Forget the episode and reseed."""
        self.rng = np.random.default_rng(seed)
        self.action = np.zeros(2)
        self.mode = "cruise"
        self.cooldown = 0.0  # metres to drive before the next junction decision
        self.turn_side = 0
        self.approach = 0.0
        self.target = 0.0
        self.cue, self.cue_age = 0, math.inf  # the side (+1 left, -1 right) of the last doorway seen
        self.recover_steps = 0
        self.speed_noise = float(self.rng.normal())
        self.turn_noise = 0.0
        self._last: np.ndarray | None = None
        self._trail: deque[tuple[float, float, float]] = deque()

    def __call__(self, obs: Any, info: dict[str, Any] | None = None) -> np.ndarray:
        env = self.env.unwrapped
        dt = env.dt
        x, y, theta = (float(a) for a in env.pose)
        moved = 0.0 if self._last is None else math.hypot(x - self._last[0], y - self._last[1])
        self._last = np.array([x, y])
        self.cooldown -= moved
        self.approach -= moved
        self.cue_age += moved

        sight = self._look(env)
        if sight["cue"] is not None:
            self.cue, self.cue_age = sight["cue"], 0.0
        self._update_noise(dt)
        if self._stuck(x, y, dt, sight):
            self.mode, self.recover_steps = "recover", max(1, round(1.2 / dt))
            self.turn_side = 1 if sight["left_space"] >= sight["right_space"] else -1
        v, w = getattr(self, f"_{self.mode}")(theta, sight)

        # Low-pass (time constant 0.25 s) then rate limits: accelerations a real base could follow.
        alpha = 1 - math.exp(-dt / 0.25)
        target = self.action + alpha * (np.array([v, w]) - self.action)
        limit = np.array([0.5 * dt, 6.0 * dt])
        step = np.minimum(np.maximum(target - self.action, -limit), limit)
        self.action = np.minimum(np.maximum(self.action + step, env.action_space.low), env.action_space.high)
        self._trail.append((x, y, float(self.action[0])))
        return self.action.astype(np.float32)

    # -- perception ----------------------------------------------------------------------------------------
    def _look(self, env: Any) -> dict[str, Any]:
        angles, hits = env.view()
        fwd, lat = hits.dist * np.cos(angles), hits.dist * np.sin(angles)
        in_path = np.abs(lat) < env.robot_radius + 0.1
        front = float(fwd[in_path].min()) if in_path.any() else float(fwd.max())
        # Side clearance across the corridor axis (not the robot's own lateral axis, which would make a
        # robot angled toward the centre line think itself centred).
        theta = float(env.pose[2])
        across = hits.dist * np.sin(angles + (theta - round(theta / (math.pi / 2)) * (math.pi / 2)))
        outer = np.abs(angles) >= 0.75 * np.abs(angles).max()
        left = across[outer & (angles > 0)]
        right = -across[outer & (angles < 0)]
        left_space = float(np.sort(left)[len(left) // 2]) if len(left) else math.inf  # a median
        right_space = float(np.sort(right)[len(right) // 2]) if len(right) else math.inf
        marker = hits.decor == DECOR_MARKER
        cue = None
        if marker.any():
            near = marker & (hits.dist < hits.dist[marker].min() + 0.4)  # the nearest doorway, if several
            side = float(np.mean(angles[near]))
            cue = None if abs(side) < 0.03 else (1 if side > 0 else -1)
        peds = env.visible_pedestrians()
        ahead = peds[(np.abs(peds[:, 1]) < 0.45) & (peds[:, 0] < 2.5)] if len(peds) else peds
        return {"front": front, "left_space": left_space, "right_space": right_space, "cue": cue,
                "pedestrian": float(ahead[0, 0]) if len(ahead) else math.inf,
                "hits": hits, "angles": angles}

    def _update_noise(self, dt: float) -> None:
        # Ornstein-Uhlenbeck: smooth random drifts of the speed (tau 2 s) and of the heading (tau 1 s).
        self.speed_noise += -self.speed_noise * dt / 2.0 + math.sqrt(dt) * float(self.rng.normal())
        self.turn_noise += -self.turn_noise * dt / 1.0 + 0.2 * math.sqrt(2 * dt) * float(self.rng.normal())

    def _speed(self, sight: dict[str, Any]) -> float:
        """Cruise speed modulated slowly, and reduced for a wall or a pedestrian ahead."""
        v = self.cruise_speed * (0.75 + 0.25 * math.tanh(self.speed_noise))
        v *= min(1.0, max(0.0, (sight["front"] - 0.4) / 0.5))
        # Slow from 1.6 m down to 30 % at 0.7 m, then stop: a finite-time halt, not an endless crawl.
        ped = sight["pedestrian"]
        return v * (0.0 if ped < 0.7 else min(1.0, 0.3 + 0.7 * (ped - 0.7) / 0.9))

    # -- modes: each returns the commanded (v, w) ----------------------------------------------------------
    def _cruise(self, theta: float, sight: dict[str, Any]) -> tuple[float, float]:
        axis = round(theta / (math.pi / 2)) * (math.pi / 2)  # the plan's corridors are axis-aligned
        left_open, right_open = sight["left_space"] > _OPEN, sight["right_space"] > _OPEN
        if sight["front"] < 0.55 or (self.cooldown <= 0 and (left_open or right_open or sight["front"] < 1.3)):
            self._decide(axis, sight, left_open, right_open)
            if self.mode != "cruise":
                return getattr(self, f"_{self.mode}")(theta, sight)
        centring = 0.0
        if not (left_open or right_open):
            centring = min(0.3, max(-0.3, 0.5 * (sight["left_space"] - sight["right_space"])))
        w = 2.0 * _wrap(axis - theta) + 4.0 * centring + self.turn_noise
        return self._speed(sight), w

    def _decide(self, axis: float, sight: dict[str, Any], left_open: bool, right_open: bool) -> None:
        options = [side for side, is_open in ((1, left_open), (-1, right_open)) if is_open]
        straight = sight["front"] > 1.6
        cue = self.cue if self.cue_age < _CUE_MEMORY else None
        if cue in options and self.rng.random() < 0.9:
            choice = cue
            self.cue_age = math.inf  # a cue serves one junction
        elif straight and (not options or self.rng.random() < (0.55 if len(options) == 2 else 0.35)):
            choice = 0
        elif options:
            choice = options[int(self.rng.integers(len(options)))]
        else:  # blocked ahead, no opening seen: turn on the spot toward the roomier side, and look again
            side = 1 if sight["left_space"] > sight["right_space"] else -1
            self.mode, self.target = "turn", axis + side * math.pi / 2
            return
        if choice == 0:
            self.cooldown = 1.6  # drive through the junction before looking for another
        else:
            # Openings show at the edge of the view ~0.7 m before they start; the branch centre is ~0.5 m on.
            self.mode, self.turn_side, self.approach = "approach", choice, 1.1

    def _approach(self, theta: float, sight: dict[str, Any]) -> tuple[float, float]:
        axis = round(theta / (math.pi / 2)) * (math.pi / 2)
        # A doorway on the other side came into view (and that side is open): follow it instead.
        if self.cue_age == 0 and self.cue == -self.turn_side:
            if sight["left_space" if self.cue > 0 else "right_space"] > _OPEN:
                self.turn_side, self.cue_age = self.cue, math.inf
        if self.approach <= 0 or sight["front"] < 0.6:
            self.mode, self.target = "turn", axis + self.turn_side * math.pi / 2
            return self._turn(theta, sight)
        return self._speed(sight), 2.0 * _wrap(axis - theta) + self.turn_noise

    def _turn(self, theta: float, sight: dict[str, Any]) -> tuple[float, float]:
        err = _wrap(self.target - theta)
        if abs(err) < 0.1:
            self.mode, self.cooldown = "cruise", 0.9
            return self._cruise(theta, sight)
        v = 0.07 if abs(err) < 1.2 and sight["front"] > 0.4 else 0.0
        return min(v, self._speed(sight) + 0.02), min(1.6, max(-1.6, 3.0 * err))

    def _recover(self, theta: float, sight: dict[str, Any]) -> tuple[float, float]:
        self.recover_steps -= 1
        if self.recover_steps <= 0:
            # Then face the most open direction in view, snapped to the corridors' axes.
            best = theta + float(sight["angles"][int(np.argmax(sight["hits"].dist))])
            self.mode, self.target = "turn", round(best / (math.pi / 2)) * (math.pi / 2)
            self._trail.clear()
        return -0.06, 1.2 * self.turn_side

    def _stuck(self, x: float, y: float, dt: float, sight: dict[str, Any]) -> bool:
        """Commanded forward for ~2 s but barely moved (and not waiting for a pedestrian)."""
        window = max(2, round(2.0 / dt))
        while len(self._trail) > window:
            self._trail.popleft()
        if self.mode == "recover" or len(self._trail) < window or sight["pedestrian"] < 1.5:
            return False
        x0, y0, _ = self._trail[0]
        commanded = sum(v for _, _, v in self._trail) / len(self._trail)
        return commanded > 0.05 and math.hypot(x - x0, y - y0) < 0.25 * commanded * window * dt
