"""The ACVG objective of one phase: roll the world model out over a window and weigh its losses."""

from __future__ import annotations

from tensordict import TensorDict, TensorDictBase
from torch import nn

from acvg_rl.method.action_loss import ActionLoss
from acvg_rl.method.adversarial_loss import AdversarialLoss
from acvg_rl.method.phases import Phase
from acvg_rl.method.reconstruction_loss import ReconstructionLoss


class ACVGObjective(nn.Module):
    """beta * (L_rec_x + L_rec_o + L_adv) + gamma * L_rec_a on a [B, K+T] window (eq. loss_ln_expand).

    The first `context_length` frames are the observed context; the world model predicts the rest
    with the phase's action mode. Returns a TensorDict of weighted loss_* terms, plus
    loss_discriminator / loss_d_real / loss_d_fake where the adversarial term is on.
    """

    def __init__(self, world_model: nn.Module, phase: Phase, context_length: int, *,
                 reconstruction: ReconstructionLoss | None = None, action: ActionLoss | None = None,
                 adversarial: AdversarialLoss | None = None) -> None:
        super().__init__()
        self.world_model, self.phase, self.context_length = world_model, phase, context_length
        self.reconstruction = reconstruction or ReconstructionLoss()
        self.action = action or ActionLoss()
        self.adversarial = adversarial if phase.adversarial else None

    def predict(self, window: TensorDictBase) -> TensorDict:
        """Split `window` into context and future; returns a [B] tensordict with the true future
        ("frame", "flow", "action": [B, T, ...]), "context" ([B, K]) and the rollout under "pred" ([B, T])."""
        k = self.context_length
        context = window[:, :k].select("frame", "flow", "action")
        future = window[:, k:].select("frame", "flow", "action")
        pred = self.world_model.rollout(context, future.shape[1], action_mode=self.phase.action_mode)
        td = TensorDict({key: future.get(key) for key in ("frame", "flow", "action")}, batch_size=window.shape[:1])
        td.set("context", context)
        td.set("pred", pred)
        return td

    def forward(self, window: TensorDictBase) -> TensorDict:
        td = self.predict(window) if "pred" not in window.keys() else window
        losses = {}
        if self.phase.beta:
            for key, value in self.reconstruction(td).items():
                losses[key] = self.phase.beta * value
            if self.adversarial is not None:
                adv = self.adversarial(td)
                losses["loss_adversarial"] = self.phase.beta * adv["loss_adversarial"]
                for key in ("loss_discriminator", "loss_d_real", "loss_d_fake"):
                    losses[key] = adv[key]
        if self.phase.gamma and getattr(self.world_model, "has_actor", False):
            losses["loss_action"] = self.phase.gamma * self.action(td)["loss_action"]
        return TensorDict(losses, batch_size=[])
