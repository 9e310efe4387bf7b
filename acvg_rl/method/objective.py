"""The ACVG objective of one phase: roll the world model out over a window and weigh its losses."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

from acvg_rl.method.action_loss import ActionLoss
from acvg_rl.method.adversarial_loss import AdversarialLoss
from acvg_rl.method.phases import Phase
from acvg_rl.method.reconstruction_loss import ReconstructionLoss


class ACVGObjective(nn.Module):
    """beta * (L_rec_x + L_rec_o + L_adv) + gamma * L_rec_a on a [B, K+T] window (eq. loss_ln_expand).

    The first `context_length` frames are the observed context; the world model predicts the rest
    with the phase's action mode. In phases that train the generator, `teacher_forcing` is the probability
    that a predicted step is fed the true action a_t instead (1: teacher forcing; in between: scheduled
    sampling; 0: the paper's rule), drawn per window and step from torch's global RNG.
    `separate_gradients` isolates the actor in the dual phase (ACVGWorldModel.rollout's isolate_actor): frame
    losses train the generator, the action loss the actor, as the official code's two tapes. Returns a TensorDict of weighted loss_* terms, plus
    loss_discriminator / loss_d_real / loss_d_fake where the adversarial term is on.
    """

    def __init__(self, world_model: nn.Module, phase: Phase, context_length: int, *,
                 reconstruction: ReconstructionLoss | None = None, action: ActionLoss | None = None,
                 adversarial: AdversarialLoss | None = None, teacher_forcing: float = 0.0,
                 separate_gradients: bool = False) -> None:
        super().__init__()
        if not 0.0 <= teacher_forcing <= 1.0:
            raise ValueError(f"teacher_forcing is a probability in [0, 1], got {teacher_forcing}")
        self.world_model, self.phase, self.context_length = world_model, phase, context_length
        self.teacher_forcing, self.separate_gradients = float(teacher_forcing), bool(separate_gradients)
        self.reconstruction = reconstruction or ReconstructionLoss()
        self.action = action or ActionLoss()
        self.adversarial = adversarial if phase.adversarial else None

    def predict(self, window: TensorDictBase) -> TensorDict:
        """Split `window` into context and future; returns a [B] tensordict with the true future
        ("frame", "flow", "action": [B, T, ...]), "context" ([B, K]) and the rollout under "pred" ([B, T])."""
        k = self.context_length
        context = window[:, :k].select("frame", "flow", "action")
        future = window[:, k:].select("frame", "flow", "action")
        horizon = future.shape[1]
        mask = None
        if self.teacher_forcing > 0 and self.phase.train_generator:
            mask = torch.rand(window.shape[0], horizon, device=window.device) < self.teacher_forcing
        isolate = self.separate_gradients and self.phase.train_generator and self.phase.train_actor
        pred = self.world_model.rollout(context, horizon, action_mode=self.phase.action_mode,
                                        future_actions=future.get("action") if mask is not None else None,
                                        teacher_mask=mask, isolate_actor=isolate)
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
