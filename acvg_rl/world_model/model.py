"""The ACVG world model: a frame generator and an optional actor, rolled out over a context window.

Time indexing: the context holds x_0..x_{K-1}, o_0..o_{K-1} (o_0 = 0) and a_0..a_{K-1}.
The generator steps t = 0..K-1 over the real (x_t, o_t, a_t) to warm up its ConvLSTM; its prediction at
t = K-1 is x~_K. After the context it consumes its own x~_t and o~_t = x~_t - x~_{t-1} (o~_K = x~_K - x_{K-1}).
The actor's LSTMCell reads a_0..a_{K-1}; at step t it reads chi~_{t+1} and predicts a~_{t+1}, so a~_K
comes with x~_K. The action paired with x~_t (and fed to the generator at step t >= K) is

  closed_loop  a~_t, the actor's prediction (the paper's inference, and the "delayed actor" of dual
               training); models without an actor hold a_{K-1} instead
  fixed        a_{K-1}, held (generator training phase)
  given        a_t from `future_actions` (a_K..a_{K+T-1})

With `teacher_mask` [*, T] (bool), the steps where it is True take a_t from `future_actions` whatever the
mode: teacher forcing (all True) or scheduled sampling (a random share) while training.

Pairing convention (differs from the official code): x_t is paired with the action a_t taken at t, so
a_t acts on the step x_t -> x_{t+1}, and o_0 = 0. The official code pairs o_{t+1} with a_t over the context,
so there an action acts one step later than here.

Whatever the mode, the actor's LSTMCell reads the action actually paired with each frame.
Everything is differentiable; no gradient is stopped anywhere (unless `isolate_actor`).
"""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torch import nn

from acvg_rl.models.actor import Actor
from acvg_rl.models.generator import FramePredictor
from acvg_rl.world_model.actions import ActionConvention
from acvg_rl.world_model.step import WorldModelStep, state_keys

ACTION_MODES = ("closed_loop", "fixed", "given")


class ACVGWorldModel(nn.Module):
    """generator (+ actor) with a batched `rollout` and an equivalent stepwise API (`init_state`, `step`).

    State tensordict (batch = the context's leading dims):
      "frame" x~_t, "flow" o~_t, "held_action" a_{K-1}, "latent" chi~_t (if the generator has one),
      "action_pred" a~_t (if there is an actor), ("generator", name) recurrent tensors,
      ("actor", "h"/"c") the actor's LSTMCell state.

    Every step, in `rollout`, `step`, `init_state`'s last context step and `ImaginationEnv`, runs
    `step_module()`: a `WorldModelStep` over the generator's and the actor's `td_module()`s.

    Relation to TorchRL: this is not a `torchrl.modules.WorldModel` (encoder / dynamics / reward head on a
    latent). Its `init_state` plays the encoder (it warms the recurrent state up over K observed frames),
    `step_module()` the dynamics, a TensorDictModule writing ("next", *) like the transition model of a
    `torchrl.modules.WorldModelWrapper`; there is no reward head: `ImaginationEnv` (a `ModelBasedEnvBase`
    like `torchrl.envs.model_based.WorldModelEnv`) scores imagined frames with its `reward_fn` and builds its
    specs from the model instead of a reference env. `rollout` is the training path: the same steps, batched
    over a window, with the `fixed` / `given` action modes and teacher forcing.
    """

    def __init__(self, generator: FramePredictor, actor: Actor | None = None) -> None:
        super().__init__()
        if actor is not None and generator.latent_shape is None:
            raise ValueError("an actor reads the generator's latent, but this generator has none")
        self.generator = generator
        self.actor = actor
        #: what its actions mean (normalizers, the training range); set by training and by model.pt, else None
        self.action_convention: ActionConvention | None = None

    @property
    def has_actor(self) -> bool:
        return self.actor is not None

    @property
    def action_conditioned(self) -> bool:
        return bool(self.generator.action_conditioned)

    @property
    def image_size(self) -> int:
        return self.generator.image_size

    @property
    def image_channels(self) -> int:
        return self.generator.image_channels

    @property
    def action_dim(self) -> int:
        return self.generator.action_dim

    @property
    def state_keys(self) -> list[NestedKey]:
        """Every key of the state tensordict."""
        return state_keys(self.generator, self.actor)

    # ------------------------------------------------------------------ stepwise API
    def init_state(self, context: TensorDictBase, isolate_actor: bool = False,
                   target_frame: torch.Tensor | None = None, actor_actions: torch.Tensor | None = None) -> TensorDict:
        """Warm up over a context of batch [*, K] and return the state at t = K (holding x~_K, a~_K).

        Steps 0..K-2 only advance the recurrent states (`observe`: no prediction is needed); the last
        context step is an ordinary `step_module` step from x_{K-1}, o_{K-1} with a_{K-1}.
        target_frame: the true x_K [*, 3, H, W], for a stochastic generator's posterior step (the state
        then holds its "kl").
        actor_actions: what the actor's LSTMCell reads over the context [*, K, m] in place of the context's
        actions (which the generator reads); None: the same."""
        frames, flows, actions, lead = self._check_context(context)
        b, k = frames.shape[:2]
        if actor_actions is None:
            actor_actions = actions
        else:
            actor_actions = self._check_actor_actions(actor_actions, lead, k).reshape(-1, k, self.action_dim)
        gen = self.generator.init_state(b, frames.device, frames.dtype)
        act = self.actor.init_state(b, frames.device, frames.dtype) if self.has_actor else None
        for t in range(k - 1):
            gen = self.generator.observe(frames[:, t], flows[:, t], actions[:, t], gen)
            if act is not None:
                act = self.actor.observe(actor_actions[:, t], act)
        last = TensorDict({"frame": frames[:, -1], "flow": flows[:, -1], "held_action": actions[:, -1]}, batch_size=[b])
        if gen:
            last.set("generator", TensorDict(dict(zip(self.generator.state_names, gen)), batch_size=[b]))
        if act is not None:
            last.set("actor", TensorDict(dict(zip(self.actor.state_names, act)), batch_size=[b]))
        if target_frame is not None:
            target_frame = target_frame.reshape(b, *target_frame.shape[len(lead):])
        actor_last = None if actor_actions is actions else actor_actions[:, -1]
        state = self.step_module(isolate_actor).transition(last, actions[:, -1], target_frame, actor_last)
        return state.reshape(*lead)

    def step(self, state: TensorDictBase, action: torch.Tensor | None = None,
             isolate_actor: bool = False) -> tuple[TensorDict, TensorDict]:
        """Pair `action` (a_t; None = closed loop: "action_pred", or "held_action" without an actor) with
        the state's frame x~_t and predict t+1 through `step_module`. Any batch dims.
        -> (state at t+1, prediction at t+1). isolate_actor: see `WorldModelStep`."""
        if action is None:
            action = state.get("action_pred") if self.has_actor else state.get("held_action")
        return self._advance(self.step_module(isolate_actor), state, action)

    # ------------------------------------------------------------------ batched rollout
    def rollout(
        self,
        context: TensorDictBase,
        horizon: int,
        action_mode: str = "closed_loop",
        future_actions: torch.Tensor | None = None,
        teacher_mask: torch.Tensor | None = None,
        isolate_actor: bool = False,
        future_frames: torch.Tensor | None = None,
        actor_actions: torch.Tensor | None = None,
    ) -> TensorDict:
        """Predict x~_K..x~_{K+T-1} (T = horizon) from a context of batch [*, K].

        teacher_mask: optional bool [*, T]; where True, the step takes a_t from `future_actions`.
        isolate_actor: see `step` (also at the last context step).
        future_frames: the true x_K..x_{K+T-1} [*, T, 3, H, W], for a stochastic generator in training: each
            step's latent comes from its posterior given the true next frame (without them, from its prior).
        actor_actions: [*, K + T, m], what the actor's LSTMCell reads wherever the generator reads a recorded
            action: a_0..a_{K-1} over the context, then (given, teacher-forced, or the held a_{K-1}) its own
            copy; the actor's predictions are read by both. None: the actor reads what the generator reads.
            A training objective perturbs the generator's actions and keeps the actor's clean with it.
        Returns a TensorDict of batch [*, T]: "frame", "flow", "action" (paired with each frame),
        "latent" (if any), "action_pred" (the actor's a~_t, if there is an actor) and, with future_frames,
        "kl" (each step's KL(posterior || prior)).
        """
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if future_frames is not None:
            if not self.generator.stochastic:
                raise ValueError("future_frames feed a stochastic generator's posterior; this generator is deterministic")
            lead = context.batch_size[:-1]
            if tuple(future_frames.shape[:len(lead)]) != tuple(lead) or future_frames.dim() != len(lead) + 4 \
                    or future_frames.shape[len(lead)] < horizon:
                raise ValueError(f"future_frames must be [{', '.join(map(str, lead))}, >= {horizon}, C, H, W], "
                                 f"got {list(future_frames.shape)}")
        target = (lambda i: future_frames[..., i, :, :, :]) if future_frames is not None else (lambda i: None)
        actor_context = actor_future = None
        if actor_actions is not None:
            if not self.has_actor:
                raise ValueError("actor_actions are what an actor reads; this model has no actor")
            k = context.batch_size[-1]
            actor_actions = self._check_actor_actions(actor_actions, context.batch_size[:-1], k + horizon)
            actor_context, actor_future = actor_actions[..., :k, :], actor_actions[..., k:, :]
        state = self.init_state(context, isolate_actor, target(0), actor_context)
        lead = state.batch_size
        if action_mode == "given" or teacher_mask is not None:
            future_actions = self._check_future_actions(future_actions, lead, horizon)
        elif future_actions is not None:
            raise ValueError(f"future_actions are only read in action_mode='given' or with a teacher_mask, "
                             f"not in {action_mode!r}")
        if teacher_mask is not None and tuple(teacher_mask.shape) != (*lead, horizon):
            raise ValueError(f"teacher_mask must be [{', '.join(map(str, lead))}, {horizon}], "
                             f"got {list(teacher_mask.shape)}")
        closed = action_mode == "closed_loop" and self.has_actor
        step = self.step_module(isolate_actor)
        # Per key, the list of its tensors over time, stacked once at the end (no per-step select or
        # TensorDict stack: docs/experiments.md, "Speed levers measured").
        keys = self._prediction_keys() + (["kl"] if future_frames is not None else [])
        outputs = {key: [state.get(key)] for key in keys}
        actions = []
        for i in range(horizon):
            actor_action = None  # what the actor reads in place of `action`, where it has its own copy
            if action_mode == "given":
                action = future_actions[..., i, :]
                actor_action = actor_future[..., i, :] if actor_future is not None else None
            else:
                action = state.get("action_pred") if closed else state.get("held_action")
                if actor_future is not None and not closed:
                    actor_action = actor_context[..., -1, :]
                if teacher_mask is not None:
                    action = torch.where(teacher_mask[..., i, None], future_actions[..., i, :], action)
                    if actor_future is not None:
                        own = state.get("action_pred") if closed else actor_context[..., -1, :]
                        actor_action = torch.where(teacher_mask[..., i, None], actor_future[..., i, :], own)
            actions.append(action)
            if i < horizon - 1:
                state = step.transition(state, action, target(i + 1), actor_action)
                for key, values in outputs.items():
                    values.append(state.get(key))
        dim = len(lead)
        out = TensorDict({key: torch.stack(values, dim) for key, values in outputs.items()},
                         batch_size=[*lead, horizon], device=state.device)
        out.set("action", torch.stack(actions, dim))
        return out

    def forward(self, context: TensorDictBase, horizon: int, action_mode: str = "closed_loop",
                future_actions: torch.Tensor | None = None, teacher_mask: torch.Tensor | None = None,
                isolate_actor: bool = False, future_frames: torch.Tensor | None = None,
                actor_actions: torch.Tensor | None = None) -> TensorDict:
        """Same as `rollout` (so wrappers that call the module, e.g. DDP, run the rollout)."""
        return self.rollout(context, horizon, action_mode, future_actions, teacher_mask, isolate_actor, future_frames,
                            actor_actions)

    def as_torchrl_world_model(self, reward=None):
        """This model as a `torchrl.modules.WorldModel` (encoder: context -> state, dynamics: the step module,
        reward head: `reward`, an imagination reward module, or 0): `acvg_rl.world_model.torchrl_api`."""
        from acvg_rl.world_model.torchrl_api import as_torchrl_world_model

        return as_torchrl_world_model(self, reward)

    def step_module(self, isolate_actor: bool = False) -> WorldModelStep:
        """This model's one-step transition as a TensorDictModule (what the imagination env runs)."""
        # Built per call (cheap next to one step) and never registered as a submodule: it wraps the same
        # generator and actor objects, which must not appear twice in state_dict().
        return WorldModelStep(self.generator, self.actor, isolate_actor=isolate_actor)

    # ------------------------------------------------------------------ helpers
    def _advance(self, step: WorldModelStep, state: TensorDictBase, action: torch.Tensor) -> tuple[TensorDict, TensorDict]:
        new = step.transition(state, action)  # = step(state with "action")["next"], without copying the state
        return new, new.select(*self._prediction_keys())

    def _prediction_keys(self) -> list[str]:
        keys = ["frame", "flow"]
        if self.generator.latent_shape is not None:
            keys.append("latent")
        if self.has_actor:
            keys.append("action_pred")
        return keys

    def _check_context(self, context: TensorDictBase):
        if context.batch_dims < 1:
            raise ValueError("the context needs a time dimension: batch [*, K]")
        missing = [k for k in ("frame", "flow", "action") if k not in context.keys()]
        if missing:
            raise KeyError(f"the context lacks {missing}; it needs 'frame', 'flow' and 'action' [*, K, ...]")
        lead, k = context.batch_size[:-1], context.batch_size[-1]
        if k < 1:
            raise ValueError("the context is empty (K = 0)")
        c, s, m = self.image_channels, self.image_size, self.action_dim
        frames = context.get("frame").reshape(-1, k, *context.get("frame").shape[context.batch_dims:])
        flows = context.get("flow").reshape(-1, k, *context.get("flow").shape[context.batch_dims:])
        actions = context.get("action").reshape(-1, k, *context.get("action").shape[context.batch_dims:])
        for name, x, shape in (("frame", frames, (c, s, s)), ("flow", flows, (c, s, s)), ("action", actions, (m,))):
            if tuple(x.shape[2:]) != shape:
                raise ValueError(f"context {name!r} must be [*, K, {', '.join(map(str, shape))}], "
                                 f"got {list(context.get(name).shape)}")
        return frames, flows, actions, lead

    def _check_actor_actions(self, actor_actions: torch.Tensor, lead: torch.Size, length: int) -> torch.Tensor:
        """[*lead, >= length, m] -> [*lead, length, m] (init_state flattens lead itself)."""
        if tuple(actor_actions.shape[:len(lead)]) != tuple(lead) or actor_actions.dim() != len(lead) + 2 \
                or actor_actions.shape[-1] != self.action_dim or actor_actions.shape[-2] < length:
            raise ValueError(f"actor_actions must be [{', '.join(map(str, lead))}, >= {length}, {self.action_dim}], "
                             f"got {list(actor_actions.shape)}")
        return actor_actions[..., :length, :]

    def _check_future_actions(self, future_actions, lead: torch.Size, horizon: int) -> torch.Tensor:
        if future_actions is None:
            raise ValueError("action_mode='given' needs future_actions [*, T, m] = a_K..a_{K+T-1}")
        if tuple(future_actions.shape[:len(lead)]) != tuple(lead) or future_actions.dim() != len(lead) + 2 \
                or future_actions.shape[-1] != self.action_dim or future_actions.shape[-2] < horizon:
            raise ValueError(f"future_actions must be [{', '.join(map(str, lead))}, >= {horizon}, {self.action_dim}], "
                             f"got {list(future_actions.shape)}")
        return future_actions

