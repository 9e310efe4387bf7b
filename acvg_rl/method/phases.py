"""The three training phases of the paper and the selective freezing each one implies."""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn


@dataclass(frozen=True)
class Phase:
    """One training phase: the loss weights (beta on the generator's likelihood, gamma on the actor's),
    how future actions reach the generator, and which networks learn."""

    name: str
    beta: float
    gamma: float
    action_mode: str
    train_generator: bool
    train_actor: bool

    @property
    def adversarial(self) -> bool:
        """The adversarial term sharpens generated frames: only where the generator learns."""
        return self.train_generator


PHASES: dict[str, Phase] = {
    # Future actions held at the last observed one; only the generator (and discriminator) learn.
    "generator": Phase("generator", beta=1.0, gamma=0.0, action_mode="fixed", train_generator=True, train_actor=False),
    # The generator frozen and in inference mode; the actor learns from its predicted latents.
    "actor": Phase("actor", beta=0.0, gamma=1.0, action_mode="closed_loop", train_generator=False, train_actor=True),
    # Both learn; the generator is fed the actor's (one-step delayed) prediction of the current action.
    "dual": Phase("dual", beta=1.0, gamma=1.0, action_mode="closed_loop", train_generator=True, train_actor=True),
}


def phases_for(has_actor: bool) -> list[str]:
    """The phases a model trains in: all three for ACVG, the generator phase alone without an actor."""
    return ["generator", "actor", "dual"] if has_actor else ["generator"]


def _set(module: nn.Module | None, trainable: bool) -> list[nn.Parameter]:
    if module is None:
        return []
    module.train(trainable)
    for p in module.parameters():
        p.requires_grad_(trainable)
    return list(module.parameters()) if trainable else []


def configure_trainable(world_model: nn.Module, phase: Phase) -> dict[str, list[nn.Parameter]]:
    """Freeze what `phase` does not train (requires_grad off and eval mode: frozen means frozen) and
    return the parameters it does train, by network."""
    return {
        "generator": _set(world_model.generator, phase.train_generator),
        "actor": _set(getattr(world_model, "actor", None), phase.train_actor),
    }
