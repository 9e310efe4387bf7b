"""Model-predictive control in imagination: every real step, warm a world model up on the last K real
frames, let a TorchRL planner (CEM or MPPI) choose the action inside an `ImaginationEnv`, act with its
first action on the real env."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.envs import Transform, TransformedEnv
from torchrl.modules import ValueOperator
from torchrl.modules.planners import CEMPlanner, MPCPlannerBase, MPPIPlanner
from torchrl.objectives.value import TDLambdaEstimator

from acvg_rl.control.goal_score import GoalViewScore
from acvg_rl.data.transforms import frames_to_float
from acvg_rl.world_model import ACVGWorldModel, ImaginationEnv

PLANNERS = ("cem", "mppi")


class ForwardSpeedBonus(Transform):
    """Adds `weight` * a_t[index] / bound to each imagined step's reward: a cost on the planned action
    (progress), not on the imagined frames. Without it a planner has no reason to drive: the image
    score alone is as high standing still in a clear corridor."""

    def __init__(self, weight: float, bound: float, index: int = 0) -> None:
        super().__init__(in_keys=["action"], out_keys=["reward"])
        self.weight, self.bound, self.index = float(weight), float(bound), int(index)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        speed = tensordict.get("action")[..., self.index : self.index + 1] / self.bound
        next_tensordict.set("reward", next_tensordict.get("reward") + self.weight * speed)
        return next_tensordict


class ZeroValue(nn.Module):
    """V(s) = 0 for every imagined state: MPPI's advantage is then the return over the planning horizon
    (no learned value bootstraps beyond it)."""

    def forward(self, frame: torch.Tensor) -> torch.Tensor:
        return frame.new_zeros(*frame.shape[:-3], 1)


def make_planner(kind: str, env: ImaginationEnv | TransformedEnv, horizon: int, candidates: int, top_k: int, optim_steps: int,
                 temperature: float = 10.0) -> MPCPlannerBase:
    """torchrl's CEMPlanner or MPPIPlanner over `env`. MPPI weighs its top-k candidates by
    exp(temperature * advantage), the advantage from TD(lambda=1, gamma=1) with a zero value: the
    imagined return of each candidate."""
    if kind == "cem":
        return CEMPlanner(env, planning_horizon=horizon, optim_steps=optim_steps, num_candidates=candidates,
                          top_k=top_k)
    if kind == "mppi":
        value = ValueOperator(ZeroValue(), in_keys=["frame"])
        advantage = TDLambdaEstimator(gamma=1.0, lmbda=1.0, value_network=value)
        return MPPIPlanner(env, advantage, temperature=temperature, planning_horizon=horizon,
                           optim_steps=optim_steps, num_candidates=candidates, top_k=top_k)
    raise ValueError(f"unknown planner {kind!r}; expected one of {PLANNERS}")


class MPCController:
    """A real-env policy: the TorchRL tensordict of a real step ("frame", "goal": uint8 [H, W, 3]) ->
    the raw action [m] (env units) to apply.

    At real step t the model warms up on frames x_{t-K+1}..x_{t-1} with the actions taken there; the
    state's frame and flow are then set to the real x_t and x_t - x_{t-1}, so the generator has seen the
    last K real frames and the planner's first action is exactly a_t (the action paired with x_t).
    Before the K-th step the history is padded with the first frame and zero actions (a robot at rest).
    The planner's reward per imagined step is `score(x~_{t+1})` (a `GoalViewScore`: pictures only)
    plus `speed_weight` * v_t / v_max (`ForwardSpeedBonus`: the planned action only).

    Actions: the model's are normalized, raw = normalized * `action_normalizers`; the planner searches
    `action_scale` (per dimension, a fraction) of the real action range, e.g. (1, 0.35): full speed
    range, turn rates up to 0.35 * 2.84 rad/s (CEM's first samples are N(0, 1), so a full turn range
    would mostly spin).

    `autocast_dtype` (e.g. torch.bfloat16) runs the model's imagined steps under autocast (`ImaginationEnv`).
    """

    def __init__(self, model: ACVGWorldModel, planner: str, action_low: Sequence[float], action_high: Sequence[float],
                 action_normalizers: Sequence[float], score: GoalViewScore | None = None, context: int = 5,
                 horizon: int = 3, candidates: int = 8, top_k: int = 3, optim_steps: int = 2,
                 temperature: float = 10.0, speed_weight: float = 0.5,
                 action_scale: Sequence[float] = (1.0, 0.35), device: torch.device | str = "cpu",
                 autocast_dtype: torch.dtype | None = None) -> None:
        if context < 2:
            raise ValueError(f"context must be >= 2 (K-1 frames warm the model up, the K-th is the current one), "
                             f"got {context}")
        if not 1 <= top_k <= candidates:
            raise ValueError(f"need 1 <= top_k <= candidates, got top_k={top_k}, candidates={candidates}")
        self.model, self.k, self.device = model, int(context), torch.device(device)
        self.normalizers = torch.as_tensor(action_normalizers, dtype=torch.float32, device=self.device)
        low = torch.as_tensor(action_low, dtype=torch.float32, device=self.device)
        high = torch.as_tensor(action_high, dtype=torch.float32, device=self.device)
        self.raw_low, self.raw_high = low, high
        scale = torch.as_tensor(action_scale, dtype=torch.float32, device=self.device).expand_as(low)
        if not ((scale > 0) & (scale <= 1)).all():
            raise ValueError(f"action_scale must be in (0, 1] per dimension, got {list(action_scale)}")
        bound = torch.minimum(low.abs(), high.abs()) / self.normalizers * scale
        self.score = score if score is not None else GoalViewScore()
        self.imagination = ImaginationEnv(model, batch_size=[], action_bound=bound.tolist(), reward_fn=self.score,
                                          device=self.device, autocast_dtype=autocast_dtype)
        self.env = TransformedEnv(self.imagination, ForwardSpeedBonus(speed_weight, float(bound[0])))
        self.planner = make_planner(planner, self.env, horizon, candidates, top_k, optim_steps, temperature)
        self.imagined: torch.Tensor | None = None  # x~_{t+1} under the chosen action, when `imagine` is set
        self.imagine = False

    def reset(self, seed: int, tensordict: TensorDictBase) -> None:
        """A new episode: forget the history; the planner's sampling is seeded by `seed`."""
        torch.manual_seed(seed)  # torchrl's planners draw candidates from the global generator
        self.frames: list[torch.Tensor] = []
        self.actions: list[torch.Tensor] = []

    def __call__(self, tensordict: TensorDictBase) -> torch.Tensor:
        frame = _to_float(tensordict.get("frame"), self.device)
        goal = _to_float(tensordict.get("goal"), self.device)
        self.frames.append(frame)
        state = self._state()
        self.score.set_goal(goal, frame)
        with torch.no_grad():
            planned = self.planner(state)
            action = planned.get("action").clone()
            if self.imagine:
                self.imagined = self.env.step(planned.clone()).get(("next", "frame"))
        self.actions.append(action)
        return torch.minimum(torch.maximum(action * self.normalizers, self.raw_low), self.raw_high)

    def _state(self) -> TensorDictBase:
        """The imagination state at x_t: warmed up on the K-1 frames before, then given the real x_t."""
        m, k = self.normalizers.shape[0], self.k
        t = len(self.frames) - 1  # x_t is the newest frame; a_s is the action taken at frame s
        pad = max(0, k - 1 - t)
        frames = [self.frames[0]] * pad + self.frames[max(0, t - k + 1):t + 1]  # x_{t-K+1} .. x_t
        actions = [torch.zeros(m, device=self.device)] * pad + self.actions[max(0, t - k + 1):t]
        previous = self.frames[t - k] if t >= k else frames[0]  # x_{t-K}, for the first flow
        stacked = torch.stack([previous, *frames])  # x_{t-K} .. x_t
        flows = stacked[1:] - stacked[:-1]
        context = TensorDict({"frame": stacked[1:-1], "flow": flows[:-1], "action": torch.stack(actions)},
                             batch_size=[self.k - 1], device=self.device)
        self.imagination.set_context(context)
        with torch.no_grad():
            state = self.env.reset()
        state.set("frame", stacked[-1])
        state.set("flow", flows[-1])
        return state


def _to_float(frame: torch.Tensor, device: torch.device) -> torch.Tensor:
    """uint8 [H, W, 3] -> float [3, H, W] in [-1, 1]."""
    return frames_to_float(frame.to(device).permute(2, 0, 1))

