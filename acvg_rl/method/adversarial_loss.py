"""The scaled adversarial term (Mathieu et al.; MCNet's training rule) and the discriminator's loss."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import NestedKey, TensorDict, TensorDictBase
from torch import nn
from torchrl.objectives import LossModule


def margin_rule(loss_real: float, loss_fake: float, margin: float = 0.3) -> tuple[bool, bool]:
    """MCNet's rule: (update_discriminator, update_generator) from the discriminator's two BCE losses.

    The discriminator skips an update when it is already winning (either loss below `margin`), the
    generator's adversarial term is skipped when the discriminator is losing (either above 1 - margin);
    if both would skip, both update.
    """
    update_d = not (loss_fake < margin or loss_real < margin)
    update_g = not (loss_fake > 1.0 - margin or loss_real > 1.0 - margin)
    if not update_d and not update_g:
        return True, True
    return update_d, update_g


class AdversarialLoss(LossModule):
    """GAN losses over whole clips: the discriminator sees the K context frames followed by T frames,
    real or predicted.

    Returns loss_adversarial (the generator's term, `weight` * BCE(D(fake), real), 1e-4 as in the official
    code), loss_discriminator (BCE(D(real), 1) + BCE(D(fake.detach()), 0)), and the two halves of the
    latter, loss_d_real and loss_d_fake, undifferentiated inputs of `margin_rule`.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the context frames, the true future and the predicted future."""

        context_frame: NestedKey = ("context", "frame")
        frame: NestedKey = "frame"
        pred_frame: NestedKey = ("pred", "frame")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    discriminator: nn.Module

    def __init__(self, discriminator: nn.Module, *, weight: float = 1e-4, margin: float = 0.3) -> None:
        super().__init__()
        self.discriminator = discriminator
        self.weight, self.margin = weight, margin

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        context = tensordict.get(k.context_frame)
        real = torch.cat([context, tensordict.get(k.frame)], dim=1)
        pred = tensordict.get(k.pred_frame)
        fake = torch.cat([context, pred], dim=1)
        logits_real = self.discriminator(real)
        logits_fake_d = self.discriminator(fake.detach())
        loss_d_real = F.binary_cross_entropy_with_logits(logits_real, torch.ones_like(logits_real))
        loss_d_fake = F.binary_cross_entropy_with_logits(logits_fake_d, torch.zeros_like(logits_fake_d))
        # The generator's term goes through a discriminator whose weights it must not move: its gradients
        # reach only the generator because the discriminator's optimizer is stepped on loss_discriminator.
        logits_fake_g = self.discriminator(fake)
        loss_g = F.binary_cross_entropy_with_logits(logits_fake_g, torch.ones_like(logits_fake_g))
        return TensorDict(
            loss_adversarial=self.weight * loss_g,
            loss_discriminator=loss_d_real + loss_d_fake,
            loss_d_real=loss_d_real.detach(),
            loss_d_fake=loss_d_fake.detach(),
            batch_size=[],
        )
