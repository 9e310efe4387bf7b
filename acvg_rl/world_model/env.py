"""The world model as a TorchRL environment: imagined rollouts from a real context window.

Reset warms the model up over a context (batch [*, K] with "frame", "flow", "action") and the first
observation is x~_K. The context comes from `context_source` (a replay buffer or any sampler: each batch
element its own window, drawn anew at every reset, partial resets drawing only for the elements reset), else
from the reset tensordict's "context" entry (on the bare env), else from `set_context`. Each step pairs the
action a_t with the current frame x~_t and observes x~_{t+1} (so `env.rollout` with actions a_K.. equals
`ACVGWorldModel.rollout(context, T, "given", a_K..)`: both run the model's `WorldModelStep`). The whole
recurrent state travels in the tensordict (observation and state specs), so any batch works, resets can be
partial, and planners can expand it over candidates. Imagination never terminates.

Rewards are TensorDictModules reading the step's tensordict (the state at t with "action" and, with goals,
"goal", and ("next", *) the state at t+1) and writing "reward"; several are summed. A per-element "goal"
(a picture [C, H, W], e.g. a later frame of the context's clip) travels in the state when the env has goals.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.data import Bounded, Composite, ReplayBuffer, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from acvg_rl.world_model.contexts import as_context_source
from acvg_rl.world_model.input_checks import ImaginationInputError, check_action, check_context, check_goal
from acvg_rl.world_model.model import ACVGWorldModel

#: RoAM's largest normalized action: Turtlebot3 Burger's 0.22 m/s over the 0.1 m/s normalizer.
ROAM_ACTION_BOUND = 2.2


class ImaginationEnv(ModelBasedEnvBase):
    """Imagined rollouts of an `ACVGWorldModel`: TorchRL's `WorldModelEnv` idea (a `ModelBasedEnvBase`
    driving the model's step module), with a reset that warms up over a real context and specs built from
    the model.

    Args:
        world_model: the model to imagine with (its `step_module()` runs each env step); e.g.
            `acvg_rl.load_world_model(run_dir)`.
        context: optional default reset context, batch [*, K]; its leading dims set the default batch size.
            A reset tensordict's "context" (or "state", the key torchrl's DreamerActorLoss passes to the env's
            reset) overrides it and the context source.
        context_source: where resets draw their contexts: a replay buffer (`acvg_rl.data.make_replay_buffer`;
            its windows are the contexts), a `ContextSampler` (contexts and goals), or any callable
            n -> TensorDict [n] with "context" [n, K] (and "goal" [n, C, H, W] with goals).
        batch_size: env batch size (default: the context's leading dims, else []). Batch is not locked:
            reset and step accept any batch; `check_env_specs` passes at this one.
        action_bounds: (low, high), per dimension or scalars, in the model's normalized units. Default:
            the training range the model carries (`world_model.action_convention`), else `action_bound`.
        action_bound: b or (b_1, ..., b_m): a symmetric spec [-b, b] (default RoAM's 2.2), used when neither
            `action_bounds` nor the model's convention gives one.
        reward: a TensorDictModule (or a sequence of them, summed) writing "reward" [*, 1] or [*]; none gives 0.
        reward_fn: the older frame-only form: x~_{t+1} [*, 3, H, W] -> reward [*] (added to `reward`'s).
        goal: carry a per-element "goal" picture in the state (observation spec "goal" [C, H, W] in [-1, 1]),
            taken at reset from the context source's "goal", the reset tensordict's, or `set_goal`. Default:
            True when the context source draws goals or a reward module reads "goal".
        device: defaults to the model's device.
        autocast_dtype: run the model under `torch.autocast` with this dtype (e.g. torch.bfloat16 on a CPU with
            AMX or on a GPU); what the env returns stays float32, as its specs say. None: the model's precision.
        differentiable: False (default): imagination runs under `torch.no_grad()` (a rollout builds no graph,
            whatever the model's parameters). True: gradients flow through the imagined frames to the actions
            (and to the model where its parameters require them), for losses that backpropagate through
            imagination such as Dreamer's actor loss.

    Keys: observations "frame" x~_t (in [-1, 1]), "flow" o~_t, "held_action" a_{K-1}, "latent" chi~_t,
    "action_pred" a~_t (with an actor), "goal" (with goals) and the recurrent ("generator", *) /
    ("actor", *) tensors (the latter two, and "goal", are also the state spec). Action "action"; "reward",
    "done", "terminated".

    Inputs are checked (input_checks.py): a step's action must be float32 [*, m], finite and inside the
    action spec (torchrl's planners project onto it); a reset context must be finite, of the model's
    sizes, with frames in [-1, 1]. Anything else is an `ImaginationInputError` (a ValueError) of one line.

    Planners: torchrl's CEMPlanner / MPPIPlanner size their candidates from the action spec's shape, so
    they need an env whose batch size is []: `acvg_rl.control.make_planner(kind, env)` builds them over
    `env.unbatched()`, a twin of this env (same model, sources and rewards) with batch size [], and the
    planner then plans for any batch of states, including this env's.
    """

    def __init__(
        self,
        world_model: ACVGWorldModel,
        context: TensorDictBase | None = None,
        *,
        context_source: ReplayBuffer | Callable[[int], TensorDictBase] | None = None,
        batch_size: Sequence[int] | torch.Size | None = None,
        action_bounds: tuple[float | Sequence[float], float | Sequence[float]] | None = None,
        action_bound: float | Sequence[float] | None = None,
        reward: TensorDictModuleBase | Sequence[TensorDictModuleBase] | None = None,
        reward_fn: Callable[[torch.Tensor], torch.Tensor] | None = None,
        goal: bool | None = None,
        device: torch.device | str | None = None,
        autocast_dtype: torch.dtype | None = None,
        differentiable: bool = False,
    ) -> None:
        if device is None:
            param = next(world_model.parameters(), None)
            device = param.device if param is not None else torch.device("cpu")
        if batch_size is None:
            batch_size = context.batch_size[:-1] if context is not None else torch.Size([])
        self._init_kwargs = dict(context_source=context_source, action_bounds=action_bounds,
                                 action_bound=action_bound, reward=reward, reward_fn=reward_fn, goal=goal,
                                 device=device, autocast_dtype=autocast_dtype, differentiable=differentiable)
        super().__init__(world_model.step_module(), device=device, batch_size=torch.Size(batch_size),
                         allow_done_after_reset=True)
        self.model = world_model
        self.context_source = as_context_source(context_source)
        rewards = [] if reward is None else [reward] if isinstance(reward, nn.Module) else list(reward)
        for r in rewards:
            if not isinstance(r, TensorDictModuleBase):
                raise TypeError(f"reward must be a TensorDictModule (or a list of them), got {type(r).__name__}; "
                                f"a function of the frame alone goes in reward_fn")
        self.rewards = nn.ModuleList(rewards)
        self.reward_fn = reward_fn
        if goal is None:
            goal = bool(getattr(self.context_source, "has_goal", False)) or any(
                "goal" in r.in_keys for r in rewards)
        self.has_goal = bool(goal)
        self.autocast_dtype = autocast_dtype
        self.differentiable = bool(differentiable)
        self._context = None
        self._goal = None
        if context is not None:
            self.set_context(context)
        self._make_specs(self._resolve_bounds(action_bounds, action_bound))

    # ------------------------------------------------------------------ set-up
    def set_context(self, context: TensorDictBase) -> None:
        """The context used by a reset when there is no context source and the reset brings none."""
        self._context = context

    def set_goal(self, goal: torch.Tensor) -> None:
        """The goal picture [C, H, W] (or [*batch, C, H, W]) used by a reset that brings none."""
        self._goal = goal

    def unbatched(self) -> ImaginationEnv:
        """A twin of this env with batch size [] (same model, context source, rewards, default context and
        goal): what torchrl's planners need, and it still steps any batch of states."""
        twin = ImaginationEnv(self.model, batch_size=[], **self._init_kwargs)
        twin._context, twin._goal = self._context, self._goal
        return twin

    def _resolve_bounds(self, action_bounds, action_bound) -> tuple[torch.Tensor, torch.Tensor]:
        m = self.model.action_dim
        convention = getattr(self.model, "action_convention", None)
        if action_bounds is not None:
            low, high = action_bounds
        elif action_bound is None and convention is not None:
            low, high = convention.low, convention.high
        else:
            b = torch.as_tensor(ROAM_ACTION_BOUND if action_bound is None else action_bound, dtype=torch.float32)
            if not (torch.isfinite(b).all() and (b > 0).all()):
                raise ValueError(f"action_bound must be positive and finite, got {action_bound}")
            low, high = -b, b
        low = torch.as_tensor(low, dtype=torch.float32).expand(m).clone()
        high = torch.as_tensor(high, dtype=torch.float32).expand(m).clone()
        if not (torch.isfinite(low).all() and torch.isfinite(high).all() and (low <= high).all()):
            raise ValueError(f"action_bounds must be finite with low <= high, got {low.tolist()}, {high.tolist()}")
        # a dimension constant in the training data gets a sliver of range, so the spec stays a box
        high = torch.where(high > low, high, low + 1e-6)
        return low, high

    def _make_specs(self, bounds: tuple[torch.Tensor, torch.Tensor]) -> None:
        m, dev = self.model.action_dim, self.device
        low, high = (b.to(dev) for b in bounds)
        self._action_low, self._action_high = low, high
        c, s = self.model.image_channels, self.model.image_size
        obs = Composite(device=dev)
        for key, shape in _state_shapes(self.model).items():
            obs[key] = Unbounded(shape=shape, dtype=torch.float32, device=dev)
        obs["frame"] = Bounded(-1.0, 1.0, shape=(c, s, s), dtype=torch.float32, device=dev)
        if self.has_goal:
            obs["goal"] = Bounded(-1.0, 1.0, shape=(c, s, s), dtype=torch.float32, device=dev)
        self.observation_spec = obs.expand(self.batch_size).clone()
        carried = {k: obs[k].clone() for k in ("generator", "actor", "goal") if k in obs.keys()}
        self.state_spec = Composite(carried, device=dev).expand(self.batch_size).clone()
        self.action_spec = Bounded(low, high, shape=(m,), dtype=torch.float32, device=dev).expand(
            *self.batch_size, m).clone()
        self.reward_spec = Unbounded(shape=(*self.batch_size, 1), dtype=torch.float32, device=dev)

    # ------------------------------------------------------------------ reset and step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        lead = tensordict.batch_size if tensordict is not None else self.batch_size
        n = math.prod(lead)
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        rows = torch.arange(n) if mask is None else mask.reshape(n, -1).any(-1).nonzero().squeeze(-1).cpu()
        if len(rows) == 0:  # nothing to reset: placeholders only (the caller keeps every element's state)
            state = self.full_observation_spec.zero(lead[:len(lead) - self.batch_dims])
            done = torch.zeros(*lead, 1, dtype=torch.bool, device=self.device)
            return state.set("done", done).set("terminated", done.clone())
        context, goal = self._draw(tensordict, lead, rows)
        if self.has_goal:
            check_goal(goal, len(rows), self.model.image_channels, self.model.image_size)
        with self._autocast(), self._grad():
            part = self._as_float32(self.model.init_state(context.to(self.device)))
        if self.has_goal:
            part.set("goal", goal.to(self.device, torch.float32))
        if len(rows) == n:
            state = part
        else:  # partial reset: the rows not reset are placeholders, the caller keeps their old values
            state = part[:1].expand(n).clone()
            state[rows.to(self.device)] = part
        state = state.reshape(lead)
        done = torch.zeros(*lead, 1, dtype=torch.bool, device=self.device)
        state.set("done", done)
        state.set("terminated", done.clone())
        return state

    def _draw(self, tensordict: TensorDictBase | None, lead: torch.Size, rows: torch.Tensor
              ) -> tuple[TensorDictBase, torch.Tensor | None]:
        """The contexts [len(rows), K] (and goals) of the batch elements being reset."""
        n = math.prod(lead)
        given = None
        if tensordict is not None:  # "state": the name torchrl's DreamerActorLoss gives what imagination starts from
            given = tensordict.get("context", None)
            given = tensordict.get("state", None) if given is None else given
        goal = tensordict.get("goal", None) if tensordict is not None and self.has_goal else None
        if given is None and self.context_source is not None:
            drawn = self.context_source(len(rows))
            if isinstance(drawn, TensorDictBase) and "context" in drawn.keys():
                context, drawn_goal = drawn.get("context"), drawn.get("goal", None)
            else:
                context, drawn_goal = drawn, None
            self._check_context(context)
            if len(context.batch_size) != 2 or context.batch_size[0] != len(rows):
                raise ImaginationInputError(f"reset: the context source gave a batch {list(context.batch_size)} "
                                            f"for {len(rows)} contexts; expected [{len(rows)}, K]")
            return context, drawn_goal if goal is None else _rows(goal, n, rows)
        context = given if given is not None else self._context
        if context is None:
            raise ImaginationInputError(
                "reset: no context to reset from: give the env a context_source (a replay buffer or sampler), "
                "a reset tensordict with a 'context' entry (batch [*, K]) or call set_context(context)")
        self._check_context(context)
        if context.batch_dims == 1:  # one window for every element
            context = context.expand(n, *context.batch_size)
        elif tuple(context.batch_size[:-1]) != tuple(lead):
            raise ImaginationInputError(f"reset: the context's batch {list(context.batch_size[:-1])} is not the "
                                        f"reset's {list(lead)} (plus K)")
        context = context.reshape(n, context.batch_size[-1])[rows]
        if self.has_goal:
            goal = goal if goal is not None else self._goal
            if goal is not None:
                goal = goal.expand(*lead, *goal.shape[-3:]) if goal.dim() == 3 else goal
                goal = _rows(goal, n, rows)
        return context, goal

    def _check_context(self, context) -> None:
        check_context(context, self.model.image_channels, self.model.image_size, self.model.action_dim)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        check_action(tensordict.get("action", None), tensordict.get("frame").shape[:-3], self._action_low,
                     self._action_high)
        nxt = self.transition(tensordict)
        frame = nxt.get("frame")
        batch = frame.shape[:-3]
        if self.has_goal:
            nxt.set("goal", tensordict.get("goal"))
        with self._grad():
            nxt.set("reward", self._reward(tensordict, nxt, batch))
        done = torch.zeros(*batch, 1, dtype=torch.bool, device=frame.device)
        nxt.set("done", done)
        nxt.set("terminated", done.clone())
        return nxt

    def transition(self, tensordict: TensorDictBase, action: torch.Tensor | None = None) -> TensorDictBase:
        """The model's state after one step from `tensordict`'s with `action` (default its "action"), as a step of
        this env computes it (its autocast and grad mode, float32 out), without reward or done."""
        # = self.world_model(tensordict)["next"] (the step module's forward), without copying the tensordict
        with self._autocast(), self._grad():
            return self._as_float32(self.world_model.transition(tensordict, action))

    def _reward(self, tensordict: TensorDictBase, nxt: TensorDictBase, batch: torch.Size) -> torch.Tensor:
        frame = nxt.get("frame")
        reward = torch.zeros(*batch, 1, dtype=frame.dtype, device=frame.device)
        if self.rewards:
            scored = tensordict.select(*tensordict.keys(), strict=False).set("next", nxt.copy())
            for module in self.rewards:
                reward = reward + module(scored.copy()).get("reward").reshape(*batch, 1).to(frame.dtype)
        if self.reward_fn is not None:
            reward = reward + self.reward_fn(frame).reshape(*batch, 1).to(frame.dtype)
        return reward

    def _grad(self):
        return contextlib.nullcontext() if self.differentiable else torch.no_grad()

    def _autocast(self):
        if self.autocast_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.autocast_dtype)

    def _as_float32(self, state: TensorDictBase) -> TensorDictBase:
        """Autocast's lower-precision outputs back to the specs' float32."""
        if self.autocast_dtype is None:
            return state
        return state.apply(lambda t: t.float() if t.is_floating_point() and t.dtype != torch.float32 else t)

    def any_done(self, tensordict) -> bool:
        """Imagination never terminates (and this avoids a device sync)."""
        return False

    def maybe_reset(self, tensordict):
        return tensordict

    def _set_seed(self, seed: int | None) -> None:
        """Seeds the context source's draws when it can be seeded (a `ContextSampler`; a replay buffer given
        as the source is wrapped in one): `env.set_seed(s)` on a `ParallelEnv` gives each worker its own
        windows. The rest is deterministic given the context."""
        if seed is not None and hasattr(self.context_source, "seed"):
            self.context_source.seed(seed)


def _rows(x: torch.Tensor, n: int, rows: torch.Tensor) -> torch.Tensor:
    return x.reshape(n, *x.shape[-3:])[rows.to(x.device)]


def _state_shapes(model: ACVGWorldModel) -> dict:
    """Per-sample shape of every state entry, without running the model (zero states on the meta device)."""
    c, s, m = model.image_channels, model.image_size, model.action_dim
    shapes = {"frame": (c, s, s), "flow": (c, s, s), "held_action": (m,)}
    gen = model.generator
    if gen.latent_shape is not None:
        shapes["latent"] = tuple(gen.latent_shape)
    for name, t in zip(gen.state_names, gen.init_state(1, device="meta")):
        shapes[("generator", name)] = tuple(t.shape[1:])
    if model.has_actor:
        shapes["action_pred"] = (m,)
        for name, t in zip(model.actor.state_names, model.actor.init_state(1, device="meta")):
            shapes[("actor", name)] = tuple(t.shape[1:])
    return shapes


def imagined_actor_policy(world_model: ACVGWorldModel) -> TensorDictModule:
    """The model's own closed loop as a TorchRL policy: "action" = "action_pred" (a~_t), or "held_action"
    without an actor. `env.rollout(T - 1, policy)` then equals `world_model.rollout(context, T)`."""
    key = "action_pred" if world_model.has_actor else "held_action"
    return TensorDictModule(nn.Identity(), in_keys=[key], out_keys=["action"])
