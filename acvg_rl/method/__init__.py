"""ACVG's losses (TorchRL loss modules), the per-phase objective and the three training phases."""

from acvg_rl.method.action_loss import ActionLoss
from acvg_rl.method.adversarial_loss import DISCRIMINATOR_KEYS, AdversarialLoss, margin_rule
from acvg_rl.method.objective import ACVGObjective
from acvg_rl.method.phases import PHASES, Phase, configure_trainable, phases_for
from acvg_rl.method.reconstruction_loss import ReconstructionLoss

__all__ = ["ACVGObjective", "ActionLoss", "AdversarialLoss", "DISCRIMINATOR_KEYS", "PHASES", "Phase",
           "ReconstructionLoss", "configure_trainable", "margin_rule", "phases_for"]
