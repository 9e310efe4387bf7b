"""The scaled adversarial term (Mathieu et al.; MCNet's training rule) and the discriminator's loss."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import NestedKey, TensorDict, TensorDictBase
from torch import nn
from torch.func import functional_call
from torch.nn.parallel import DistributedDataParallel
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


#: The discriminator's entries of the output: not "loss_*", so that a TorchRL-style sum of the loss_* terms
#: is the generator's objective; "discriminator_loss" is what the discriminator's optimizer steps on.
DISCRIMINATOR_KEYS = ("discriminator_loss", "discriminator_loss_real", "discriminator_loss_fake")


class AdversarialLoss(LossModule):
    """GAN losses over whole clips: the discriminator sees the K context frames followed by T frames,
    real or predicted.

    Returns loss_adversarial (the generator's term, `weight` * BCE(D(fake), real), 1e-4 as in the official
    code), with `feature_matching` > 0 loss_feature_matching (pix2pixHD's: that weight times the L1 distance
    between the discriminator's activations on the fake clip and on the real one, averaged over its stages;
    the discriminator must take `return_features=True`), discriminator_loss (BCE(D(real), 1) + BCE(D(fake.detach()), 0)), and the two halves of the
    latter, discriminator_loss_real and discriminator_loss_fake, undifferentiated inputs of `margin_rule`.
    loss_adversarial reaches the generator only (it runs the discriminator on detached weights) and
    discriminator_loss the discriminator only: `sum(loss_*)` trains the generator, discriminator_loss the
    discriminator, with no gradient of one in the other's weights.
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

    def __init__(self, discriminator: nn.Module, *, weight: float = 1e-4, margin: float = 0.3,
                 feature_matching: float = 0.0) -> None:
        super().__init__()
        if not feature_matching >= 0.0:
            raise ValueError(f"feature_matching is a weight >= 0, got {feature_matching}")
        self.discriminator = discriminator
        self.weight, self.margin, self.feature_matching = weight, margin, float(feature_matching)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        context = tensordict.get(k.context_frame)
        real = torch.cat([context, tensordict.get(k.frame)], dim=1)
        pred = tensordict.get(k.pred_frame)
        fake = torch.cat([context, pred], dim=1)
        matching = self.feature_matching > 0
        if matching:
            logits_real, features_real = self.discriminator(real, return_features=True)
        else:
            logits_real = self.discriminator(real)
        logits_fake_d = self.discriminator(fake.detach())
        loss_d_real = F.binary_cross_entropy_with_logits(logits_real, torch.ones_like(logits_real))
        loss_d_fake = F.binary_cross_entropy_with_logits(logits_fake_d, torch.zeros_like(logits_fake_d))
        # The generator's term goes through the discriminator with its weights detached: the same numbers,
        # but no gradient in the discriminator's weights (buffers, e.g. BatchNorm statistics, are the module's).
        # Through the network itself, not its DistributedDataParallel wrapper: there is no gradient to average.
        network = (self.discriminator.module if isinstance(self.discriminator, DistributedDataParallel)
                   else self.discriminator)
        frozen = {name: p.detach() for name, p in network.named_parameters()}
        out = {}
        if matching:
            logits_fake_g, features_fake = functional_call(network, frozen, (fake,), {"return_features": True})
            distance = sum(F.l1_loss(f, r.detach()) for f, r in zip(features_fake, features_real))
            out["loss_feature_matching"] = self.feature_matching * distance / len(features_fake)
        else:
            logits_fake_g = functional_call(network, frozen, (fake,))
        loss_g = F.binary_cross_entropy_with_logits(logits_fake_g, torch.ones_like(logits_fake_g))
        real_key, fake_key = DISCRIMINATOR_KEYS[1:]
        out.update({"loss_adversarial": self.weight * loss_g,
                    "discriminator_loss": loss_d_real + loss_d_fake,
                    real_key: loss_d_real.detach(),
                    fake_key: loss_d_fake.detach()})
        return TensorDict(out, batch_size=[])
