"""One transition of the world model as a TensorDictModule: the single step code path of the batched
rollout, the stepwise API and the imagination env."""

from __future__ import annotations

from tensordict import NestedKey, TensorDictBase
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

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        frame = tensordict.get("frame")
        work = tensordict.select(*self._generator_in)
        if self.isolate_actor:
            work.set("action", action.detach())
        self.generator(work)
        nxt = work.get("next")
        nxt.set("flow", nxt.get("frame") - frame)
        nxt.set("held_action", tensordict.get("held_action"))
        if self.actor is not None:
            latent = nxt.get("latent")
            actor_td = tensordict.select(*self._actor_in)
            actor_td.set(("next", "latent"), latent.detach() if self.isolate_actor else latent)
            self.actor(actor_td)
            actor_next = actor_td.get("next")
            nxt.set("action_pred", actor_next.get("action_pred"))
            nxt.set("actor", actor_next.get("actor"))
        tensordict.update({"next": nxt})
        return tensordict
