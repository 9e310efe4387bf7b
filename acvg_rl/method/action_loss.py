"""The actor's loss: ||a_t - a~_t||^lambda_a over the horizon (the paper's L_rec_a, lambda_a = 2)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.objectives import LossModule


class ActionLoss(LossModule):
    """Squared error (exponent `p`, 2 in the paper) between true and predicted normalized actions.

    Reads a [B, T] tensordict with "action" (true a_t) and ("pred", "action_pred") (the actor's a~_t, which
    is also the action the generator was fed in closed loop); returns loss_action. reduction="sum": the error
    summed over action dimensions and the T steps, averaged over the batch (the paper's sums);
    "mean": averaged over batch, steps and dimensions (the official code's MSE).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the true and predicted actions."""

        action: NestedKey = "action"
        pred_action: NestedKey = ("pred", "action_pred")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, *, p: int = 2, weight: float = 1.0, reduction: str = "sum") -> None:
        super().__init__()
        if reduction not in ("sum", "mean"):
            raise ValueError(f"reduction must be 'sum' or 'mean', got {reduction!r}")
        self.p, self.weight, self.reduction = p, weight, reduction

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        target = tensordict.get(self.tensor_keys.action)
        pred = tensordict.get(self.tensor_keys.pred_action)
        err = (pred - target).abs().pow(self.p)  # [B, T, m]
        loss = err.sum(-1).mean(0).sum() if self.reduction == "sum" else err.mean()
        return TensorDict(loss_action=self.weight * loss, batch_size=[])
