"""Model-predictive control as a TorchRL policy: every real step, warm a world model up on the last K real
frames, let a TorchRL planner (CEM or MPPI) choose the action inside an `ImaginationEnv`, act with its
first action. The K-frame history travels in the tensordict, so `env.rollout(n, mpc)` and collectors with
auto-resets work as with any policy."""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import TensorDictPrimer

from acvg_rl.config_rules import first_line
from acvg_rl.control.planners import PLANNERS, make_planner, prior_key
from acvg_rl.control.rewards import ForwardSpeedReward, GoalViewReward
from acvg_rl.world_model import ACVGWorldModel, ImaginationEnv

__all__ = ["PLANNERS", "MPCPolicy"]

#: where the controller's history lives in the tensordict
HISTORY = "mpc"
#: how each decision warms the model up: over the last K frames again, or from the last decision's state
WARM_STARTS = ("window", "carry")


class MPCPolicy(TensorDictModuleBase):
    """MPC with a world model, as a TensorDictModule: reads "frame" x_t (float [3, H, W] in [-1, 1], the
    model's convention: `acvg_rl.world_model.make_model_env` gives a real env that speaks it), "goal" (when
    a reward reads it) and its history, writes "action" a_t (normalized, inside the model's action range)
    and the updated history under "next", as torchrl's recurrent modules write their state: a rollout's
    root entry is the history the decision read, ("next", HISTORY) the one after it.

    At real step t the model warms up on frames x_{t-K+1}..x_{t-1} with the actions taken there; the
    state's frame and flow are then set to the real x_t and x_t - x_{t-1}, so the generator has seen the
    last K real frames and the planner's first action is exactly a_t (the action paired with x_t).
    Before the K-th step the history is padded with the first frame and zero actions (a robot at rest).

    The history ((HISTORY, "frames") the last K frames, (HISTORY, "actions") the last K-1 actions,
    (HISTORY, "steps") how many real steps it holds) travels in the tensordict: add `policy.primer()` to
    the env the policy acts in (it zeroes the history at every reset, partial resets included).

    The planner's reward per imagined step is the env's (`rewards`; default a `GoalViewReward` and a
    `ForwardSpeedReward`). prior="actor": the planner searches corrections to the model's actor
    (`acvg_rl.control.planners.ActorPrior`); with optim_steps=0 there is no search and the action is the actor's
    own prediction for x_t (the actor alone as the controller, the prior's ablation). Set `imagine = True` to also write "imagined_frame", x~_{t+1}
    under the chosen action (for recordings).

    warm_start="carry" keeps the model's state in the history instead (HISTORY, "state"): each decision advances
    the last decision's state by one step with the action taken, a step where "window" warms up over K-1 frames
    again. The state then holds the whole episode rather than the last K frames, longer than the model was
    trained to warm up over (docs/control.md, "Latency": what it saves; its effect on episodes is not measured).

    Args:
        world_model: e.g. `acvg_rl.load_world_model(run_dir)`.
        planner: "cem" or "mppi" (torchrl's CEMPlanner / MPPIPlanner).
        context: K, the real frames the model is warmed up on each step (>= 2).
        action_bounds: (low, high) the planner searches, normalized; default the model's training range.
        autocast_dtype: run the imagined steps under autocast (e.g. torch.bfloat16).
        warm_start: "window" (warm up over the last K frames at every decision) or "carry" (above).
        compile: imagine with the generator's step compiled by torch.compile (`CompiledStep`: it compiles at the
            first decisions; the choices equal the eager ones to float rounding).
    """

    def __init__(self, world_model: ACVGWorldModel, planner: str = "cem", *, context: int = 5, horizon: int = 3,
                 candidates: int = 8, top_k: int = 3, optim_steps: int = 2, temperature: float = 10.0,
                 rewards: Sequence[TensorDictModuleBase] | None = None, prior: str = "none",
                 action_bounds: tuple[Sequence[float], Sequence[float]] | None = None,
                 device: torch.device | str = "cpu", autocast_dtype: torch.dtype | None = None,
                 warm_start: str = "window", compile: bool = False) -> None:
        super().__init__()
        if warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {warm_start!r}")
        self.warm_start = warm_start
        if int(context) < 2:
            raise ValueError(f"context must be >= 2 (K-1 frames warm the model up, the K-th is the current one), "
                             f"got {context}")
        if int(optim_steps) < 0 or int(optim_steps) == 0 and prior != "actor":
            raise ValueError(f"optim_steps must be >= 1, or 0 with prior='actor' (no search: the actor's own action), "
                             f"got optim_steps={optim_steps} with prior={prior!r}")
        if not 1 <= int(top_k) <= int(candidates):
            raise ValueError(f"need 1 <= top_k <= candidates, got top_k={top_k}, candidates={candidates}")
        self.model, self.k, self.device = planning_model(world_model, prior, compile), int(context), torch.device(device)
        if rewards is None:
            rewards = [GoalViewReward(), ForwardSpeedReward()]
        self.imagination = ImaginationEnv(self.model, batch_size=[], action_bounds=action_bounds,
                                          reward=list(rewards), device=self.device, autocast_dtype=autocast_dtype)
        self.planner = make_planner(planner, self.imagination, horizon, candidates, top_k, optim_steps,
                                    temperature, prior=prior)
        self.prior = prior
        self.search = int(optim_steps) > 0  # 0 (with the actor prior): the actor's action, no planner call
        self.has_goal = self.imagination.has_goal
        self.imagine = False
        self.in_keys = ["frame", *(["goal"] if self.has_goal else []), *self._history_keys()]
        self.out_keys = ["action", *(("next", *key) for key in self._history_keys())]

    def _history_keys(self) -> list[tuple]:
        keys = [(HISTORY, "frames"), (HISTORY, "actions"), (HISTORY, "steps")]
        return keys + ([(HISTORY, "state")] if self.warm_start == "carry" else [])

    @property
    def action_spec(self) -> Bounded:
        return self.imagination.action_spec

    def history_spec(self) -> Composite:
        """The spec of the history entries (per environment, no batch dims)."""
        c, s, m = self.model.image_channels, self.model.image_size, self.model.action_dim
        spec = Composite({
            "frames": Unbounded(shape=(self.k, c, s, s), dtype=torch.float32),
            "actions": Unbounded(shape=(self.k - 1, m), dtype=torch.float32),
            "steps": Unbounded(shape=(1,), dtype=torch.int64)})
        if self.warm_start == "carry":  # the model's state at the last decision (float32, as the env gives it)
            obs = self.imagination.observation_spec
            spec["state"] = Composite({k: obs[k].clone() for k in self.model.state_keys}).cpu()
        return Composite({HISTORY: spec})

    def primer(self) -> TensorDictPrimer:
        """The transform that puts the (empty) history into every reset: `env.append_transform(mpc.primer())`."""
        return TensorDictPrimer(self.history_spec(), reset_key="_reset", expand_specs=True)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        frame = tensordict.get("frame").to(self.device, torch.float32)
        batch = frame.shape[:-3]
        history = tensordict.get(HISTORY, None)
        if history is None:
            raise KeyError(f"MPCPolicy: the tensordict has no {HISTORY!r} history; add policy.primer() to the env "
                           f"it acts in (env.append_transform(policy.primer()))")
        frames = history.get("frames").to(self.device)
        actions = history.get("actions").to(self.device)
        steps = history.get("steps").to(self.device)
        fresh = (steps == 0).reshape(*batch, 1, 1, 1, 1)  # a new episode: the history is the first frame, at rest
        frames = torch.where(fresh, frame.unsqueeze(-4).expand_as(frames), frames)
        actions = torch.where(fresh.reshape(*batch, 1, 1), torch.zeros_like(actions), actions)
        goal = tensordict.get("goal", None)
        if self.warm_start == "carry":
            state = self._carried_state(history.get("state").to(self.device), frames, actions, frame, goal, fresh)
        else:
            state = self._state(frames, actions, frame, goal)
        if self.search:
            action = self.planner(state.clone()).get("action")
        else:  # the prior's own action: a zero correction, without building the planner's candidates
            action = torch.zeros_like(state.get(prior_key(self.imagination)))
        if self.prior == "actor":
            action = self.imagination.action_spec.project(action + state.get(prior_key(self.imagination)))
        if self.imagine:
            stepped = self.imagination.step(state.clone().set("action", action))
            tensordict.set("imagined_frame", stepped.get(("next", "frame")))
        tensordict.set("action", action)
        tensordict.set(("next", HISTORY, "frames"), torch.cat([frames[..., 1:, :, :, :], frame.unsqueeze(-4)], -4))
        tensordict.set(("next", HISTORY, "actions"), torch.cat([actions[..., 1:, :], action.unsqueeze(-2)], -2))
        tensordict.set(("next", HISTORY, "steps"), steps + 1)
        if self.warm_start == "carry":
            tensordict.set(("next", HISTORY, "state"), state.select(*self.model.state_keys))
        return tensordict

    def _carried_state(self, last: TensorDictBase, frames: torch.Tensor, actions: torch.Tensor, frame: torch.Tensor,
                       goal: torch.Tensor | None, fresh: torch.Tensor) -> TensorDictBase:
        """The state at x_t from the last decision's (at x_{t-1}) advanced by the action taken there, a_{t-1};
        a new episode warms up as "window" does."""
        if bool(fresh.all()):
            return self._state(frames, actions, frame, goal)
        batch = frame.shape[:-3]
        state = self.imagination.transition(last, actions[..., -1, :])
        state.set("frame", frame)
        state.set("flow", frame - frames[..., -1, :, :, :])
        if self.has_goal:
            state.set("goal", goal.to(self.device, torch.float32))
        done = torch.zeros(*batch, 1, dtype=torch.bool, device=self.device)
        state.set("done", done).set("terminated", done.clone())
        if bool(fresh.any()):  # the new episodes among them warm up over their first frame
            window = self._state(frames, actions, frame, goal)
            new = fresh.reshape(*batch)
            for key in self.model.state_keys:
                kept = state.get(key)
                mask = new.reshape(*batch, *[1] * (kept.dim() - len(batch)))
                state.set(key, torch.where(mask, window.get(key), kept))
        return state

    def _state(self, frames: torch.Tensor, actions: torch.Tensor, frame: torch.Tensor,
               goal: torch.Tensor | None) -> TensorDictBase:
        """The imagination state at x_t: warmed up on the K-1 frames before, then given the real x_t.
        frames [*, K, ...] = x_{t-K}..x_{t-1}, actions [*, K-1, m] = a_{t-K+1}..a_{t-1}."""
        batch = frame.shape[:-3]
        stacked = torch.cat([frames, frame.unsqueeze(-4)], -4)  # x_{t-K} .. x_t
        flows = stacked[..., 1:, :, :, :] - stacked[..., :-1, :, :, :]
        context = TensorDict({"frame": stacked[..., 1:-1, :, :, :], "flow": flows[..., :-1, :, :, :],
                              "action": actions}, batch_size=[*batch, self.k - 1], device=self.device)
        reset = TensorDict({"context": context}, batch_size=batch, device=self.device)
        if self.has_goal:
            reset.set("goal", goal.to(self.device, torch.float32))
        state = self.imagination.reset(reset)
        state.set("frame", stacked[..., -1, :, :, :])
        state.set("flow", flows[..., -1, :, :, :])
        return state.exclude("context")


def planning_model(world_model: ACVGWorldModel, prior: str, compile: bool = False) -> ACVGWorldModel:
    """The model a planner imagines with: without a prior, the generator alone (the planner gives every action,
    so the actor's predictions would be computed at each imagined step and never read); the same weights.
    compile: a copy whose generator steps through torch.compile (`CompiledStep`); the given model is unchanged."""
    if not compile and (prior != "none" or not world_model.has_actor):
        return world_model
    generator = world_model.generator
    if compile:
        generator = copy.deepcopy(generator)
        generator._step = CompiledStep(generator._step)
    planning = ACVGWorldModel(generator, world_model.actor if prior != "none" else None)
    planning.action_convention = world_model.action_convention
    return planning.train(world_model.training)


class CompiledStep:
    """A generator's one-step function through torch.compile (inductor), its weights frozen as constants
    (oneDNN's prepacked convolutions): compiled at the first calls of each batch size, then faster on a CPU
    (benchmarks/results.md, "Planning"). Frozen weights suit inference only: MPC plans without a graph.
    Where compiling fails (no C++ compiler, an unsupported platform), it warns once and steps eagerly: the same
    choices, at the eager speed."""

    def __init__(self, step) -> None:
        import torch._inductor.config as inductor_config  # imported only where compiling is asked for

        self.config = inductor_config
        self.eager = step
        self.compiled = torch.compile(step, dynamic=False)

    def __call__(self, *args):
        if self.compiled is None:
            return self.eager(*args)
        try:
            with self.config.patch(freezing=True):
                return self.compiled(*args)
        except Exception as e:  # noqa: BLE001 - torch.compile's failures vary by platform; eager is always there
            self.compiled = None
            warnings.warn(f"mpc.compile: torch.compile failed ({first_line(str(e)) or type(e).__name__}); the "
                          f"planner steps the generator eagerly", RuntimeWarning, stacklevel=2)
            return self.eager(*args)
