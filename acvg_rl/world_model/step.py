"""One transition of the world model as a TensorDictModule: the single step code path of the batched
rollout, the stepwise API and the imagination env."""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from acvg_rl.models.actor import Actor
from acvg_rl.models.generator import FramePredictor


def state_keys(generator: FramePredictor, actor: Actor | None) -> list[NestedKey]:
    """Every key of the world model's state tensordict."""
    keys: list[NestedKey] = ["frame", "flow", "held_action"]
    if generator.latent_shape is not None:
        keys.append("latent")
    if actor is not None:
        keys.append("action_pred")
        keys += [("actor", n) for n in actor.state_names]
    return keys + [("generator", n) for n in generator.state_names]


class WorldModelStep(TensorDictModuleBase):
    """(state at t, "action" a_t) -> ("next", state at t+1), through the generator's and the actor's own
    `td_module()`s.

    Reads "action", "frame", "flow", "held_action", ("generator", *) and ("actor", *) at the root (as an env
    step does) and writes every state key under "next": the generator's x~_{t+1}, chi~_{t+1} and recurrent
    state, o~_{t+1} = x~_{t+1} - x~_t, the held a_{K-1}, and the actor's a~_{t+1} and LSTMCell state.
    Any batch dims.

    isolate_actor: the generator sees a_t detached and the actor reads chi~_{t+1} detached, so frame losses
    train only the generator and the action loss only the actor (the official code's separate tapes); the
    state keeps the undetached latent.
    """

    def __init__(self, generator: FramePredictor, actor: Actor | None = None, *, isolate_actor: bool = False) -> None:
        super().__init__()
        self.generator = generator.td_module()
        self.actor = actor.td_module() if actor is not None else None
        self.isolate_actor = bool(isolate_actor)
        self.has_latent = generator.latent_shape is not None
        keys = state_keys(generator, actor)
        self._generator_in = list(self.generator.in_keys)
        self._actor_in = [k for k in self.actor.in_keys if k != ("next", "latent")] if self.actor is not None else []
        self.in_keys = list(dict.fromkeys(["action", *self._generator_in, *self._actor_in, "frame", "held_action"]))
        self.out_keys = [("next", *((k,) if isinstance(k, str) else k)) for k in keys]
        # Keys resolved once: the loop reads and writes plain tensors by these keys and calls the networks the
        # td_module()s wrap (as TensorDictModule.forward does, without its per-call key handling, a measurable
        # share of a batch-1 rollout: docs/experiments.md, "Speed levers measured").
        self._generator_out = [k[1:] for k in self.generator.out_keys]  # without the leading "next"
        self._action_index = self._generator_in.index("action")
        if self.actor is not None:
            self._actor_action_index = list(self.actor.in_keys).index("action")
            self._actor_latent_index = list(self.actor.in_keys).index(("next", "latent"))
            self._actor_out = [k[1:] for k in self.actor.out_keys]

    def transition(self, tensordict: TensorDictBase, action: torch.Tensor | None = None,
                   target_frame: torch.Tensor | None = None, actor_action: torch.Tensor | None = None) -> TensorDict:
        """The state at t+1 (what `forward` writes under "next") as a new TensorDict, from the state at t and
        a_t (`action`, default: the tensordict's "action"). The rollout's and the env's hot path.

        target_frame: the true x_{t+1}, for a stochastic generator's training step (its latent from the
        posterior); the new state then also holds "kl", KL(posterior || prior) of the step.
        actor_action: what the actor's LSTMCell reads as a_t (default: `action`, what the generator reads)."""
        get = tensordict.get
        action = get("action") if action is None else action
        inputs = [get(k) for k in self._generator_in]
        inputs[self._action_index] = action.detach() if self.isolate_actor else action
        nxt: dict = {}
        if target_frame is None:
            outputs = self.generator.module(*inputs)
        else:
            *outputs, nxt["kl"] = self.generator.module(*inputs, target=target_frame)
        for key, value in zip(self._generator_out, outputs):
            _put(nxt, key, value)
        nxt["flow"] = nxt["frame"] - get("frame")
        nxt["held_action"] = get("held_action")
        if self.actor is not None:
            latent = nxt["latent"].detach() if self.isolate_actor else nxt["latent"]
            inputs = [get(k) if k in self._actor_in else None for k in self.actor.in_keys]
            inputs[self._actor_action_index] = action if actor_action is None else actor_action
            inputs[self._actor_latent_index] = latent
            for key, value in zip(self._actor_out, self.actor.module(*inputs)):
                _put(nxt, key, value)
        return TensorDict(nxt, batch_size=tensordict.batch_size, device=tensordict.device)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        nxt = self.transition(tensordict)
        if "next" in tensordict.keys():
            tensordict.update({"next": nxt})
        else:
            tensordict.set("next", nxt)
        return tensordict


def _put(tree: dict, key: tuple, value: torch.Tensor) -> None:
    """tree[key[0]][key[1]]... = value, creating the nested dicts on the way."""
    for k in key[:-1]:
        tree = tree.setdefault(k, {})
    tree[key[-1]] = value
