"""The actor's loss: ||a_t - a~_t||^lambda_a summed over the horizon (the paper's L_rec_a, lambda_a = 2)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.objectives import LossModule


class ActionLoss(LossModule):
    """Squared error (exponent `p`, 2 in the paper) between true and predicted normalized actions.

    Reads a [B, T] tensordict with "action" (true a_t) and ("pred", "action"); returns loss_action: the
    error summed over action dimensions and the T predicted steps, averaged over the batch.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the true and predicted actions."""

        action: NestedKey = "action"
        pred_action: NestedKey = ("pred", "action")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, *, p: int = 2, weight: float = 1.0) -> None:
        super().__init__()
        self.p, self.weight = p, weight

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        target = tensordict.get(self.tensor_keys.action)
        pred = tensordict.get(self.tensor_keys.pred_action)
        err = (pred - target).abs().pow(self.p).sum(-1)  # [B, T]
        return TensorDict(loss_action=self.weight * err.mean(0).sum(), batch_size=[])
