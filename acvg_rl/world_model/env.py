"""The world model as a TorchRL environment: imagined rollouts from a real context window.

Reset warms the model up over a context (a TensorDict of batch [*, K] with "frame", "flow", "action",
e.g. a replay-buffer sample) given as the "context" entry of the reset tensordict or with
`set_context`; the first observation is x~_K. Each step pairs the action a_t with the current frame
x~_t and observes x~_{t+1} (so `env.rollout` with actions a_K.. equals
`ACVGWorldModel.rollout(context, T, "given", a_K..)`: both run the model's `WorldModelStep`, the reset
through `init_state`, each env step directly). The whole recurrent state travels in the tensordict
(observation and state specs), so any batch works and planners can expand it over candidates.
Imagination never terminates; the reward is `reward_fn(x~_{t+1})`, 0 by default.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from acvg_rl.world_model.input_checks import check_action, check_context
from acvg_rl.world_model.model import ACVGWorldModel

#: RoAM's largest normalized action: Turtlebot3 Burger's 0.22 m/s over the 0.1 m/s normalizer.
ROAM_ACTION_BOUND = 2.2


class ImaginationEnv(ModelBasedEnvBase):
    """Imagined rollouts of an `ACVGWorldModel`: TorchRL's `WorldModelEnv` idea (a `ModelBasedEnvBase`
    driving the model's step module), with a reset that warms up over a real context and specs built from
    the model.

    Args:
        world_model: the model to imagine with (its `step_module()` runs each env step).
        context: optional default reset context, batch [*, K]; its leading dims set the default batch size.
        batch_size: env batch size (default: the context's leading dims, else []). Batch is not locked:
            reset and step accept any batch.
        action_bound: b or per-dimension (b_1, ..., b_m): the action spec is [-b, b] (RoAM: 2.2).
        reward_fn: frame [*, 3, H, W] -> reward [*] or [*, 1]; None gives 0.
        device: defaults to the model's device.
        autocast_dtype: run the model under `torch.autocast` with this dtype (torch.bfloat16: an MPC decision
            1.44x faster at one thread, 1.28x at two, on a CPU with AMX: benchmarks/results.md, "Planning");
            what the env returns stays float32, as its specs say. None (the default): the model's precision.

    Keys: observations "frame" x~_t (in [-1, 1]), "flow" o~_t, "held_action" a_{K-1}, "latent" chi~_t,
    "action_pred" a~_t (with an actor) and the recurrent ("generator", *) / ("actor", *) tensors
    (the latter two are also the state spec). Action "action"; "reward", "done", "terminated".

    Inputs are checked (input_checks.py): a step's action must be float32 [*, m], finite and inside the
    action spec (torchrl's planners project onto it); a reset context must be finite, of the model's
    sizes, with frames in [-1, 1]. Anything else is an `ImaginationInputError` (a ValueError) of one line.

    For torchrl's planners (CEMPlanner, MPPIPlanner) build it with batch_size=[]: they size candidate
    actions from the action spec's shape, so the spec must carry no batch dims; a batched context still works.
    """

    def __init__(
        self,
        world_model: ACVGWorldModel,
        context: TensorDictBase | None = None,
        *,
        batch_size: Sequence[int] | torch.Size | None = None,
        action_bound: float | Sequence[float] = ROAM_ACTION_BOUND,
        reward_fn: Callable[[torch.Tensor], torch.Tensor] | None = None,
        device: torch.device | str | None = None,
        autocast_dtype: torch.dtype | None = None,
    ) -> None:
        if device is None:
            param = next(world_model.parameters(), None)
            device = param.device if param is not None else torch.device("cpu")
        if batch_size is None:
            batch_size = context.batch_size[:-1] if context is not None else torch.Size([])
        super().__init__(world_model.step_module(), device=device, batch_size=torch.Size(batch_size),
                         allow_done_after_reset=True)
        self.model = world_model
        self.reward_fn = reward_fn
        self.autocast_dtype = autocast_dtype
        self._context = None
        if context is not None:
            self.set_context(context)
        self._make_specs(action_bound)

    def set_context(self, context: TensorDictBase) -> None:
        """The context used by a reset that brings none."""
        self._context = context

    def _make_specs(self, action_bound: float | Sequence[float]) -> None:
        m, dev = self.model.action_dim, self.device
        bound = torch.as_tensor(action_bound, dtype=torch.float32).expand(m)
        if not (torch.isfinite(bound).all() and (bound > 0).all()):
            raise ValueError(f"action_bound must be positive and finite, got {action_bound}")
        self._action_bound = bound.to(dev)
        c, s = self.model.image_channels, self.model.image_size
        obs = Composite(device=dev)
        for key, shape in _state_shapes(self.model).items():
            obs[key] = Unbounded(shape=shape, dtype=torch.float32, device=dev)
        obs["frame"] = Bounded(-1.0, 1.0, shape=(c, s, s), dtype=torch.float32, device=dev)
        self.observation_spec = obs.expand(self.batch_size).clone()
        recurrent = {k: obs[k].clone() for k in ("generator", "actor") if k in obs.keys()}
        self.state_spec = Composite(recurrent, device=dev).expand(self.batch_size).clone()
        self.action_spec = Bounded(-bound, bound, shape=(m,), dtype=torch.float32, device=dev).expand(
            *self.batch_size, m).clone()
        self.reward_spec = Unbounded(shape=(*self.batch_size, 1), dtype=torch.float32, device=dev)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        context = tensordict.get("context", None) if tensordict is not None else None
        if context is None:
            context = self._context
        if context is None:
            raise RuntimeError("ImaginationEnv needs a context to reset from: pass a tensordict with a 'context' "
                               "entry (batch [*, K], keys 'frame', 'flow', 'action') or call set_context(context)")
        check_context(context, self.model.image_channels, self.model.image_size, self.model.action_dim)
        with self._autocast():
            state = self._as_float32(self.model.init_state(context.to(self.device)))
        done = torch.zeros(*state.batch_size, 1, dtype=torch.bool, device=self.device)
        state.set("done", done)
        state.set("terminated", done.clone())
        return state

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        check_action(tensordict.get("action", None), tensordict.get("frame").shape[:-3], -self._action_bound,
                     self._action_bound)
        # = self.world_model(tensordict)["next"] (the step module's forward), without copying the tensordict
        with self._autocast():
            nxt = self._as_float32(self.world_model.transition(tensordict))
        frame = nxt.get("frame")
        batch = frame.shape[:-3]
        if self.reward_fn is None:
            reward = torch.zeros(*batch, 1, dtype=frame.dtype, device=frame.device)
        else:
            reward = self.reward_fn(frame).reshape(*batch, 1).to(frame.dtype)
        nxt.set("reward", reward)
        done = torch.zeros(*batch, 1, dtype=torch.bool, device=frame.device)
        nxt.set("done", done)
        nxt.set("terminated", done.clone())
        return nxt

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
        """Deterministic given the context: nothing to seed."""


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
