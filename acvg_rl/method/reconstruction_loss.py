"""The generator's reconstruction loss: L_rec_x + L_rec_o of the paper (eqs. L_rec_x, L_rec_o)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.objectives import LossModule


#: How ReconstructionLoss weighs the T predicted steps against each other.
STEP_WEIGHTINGS = ("uniform", "inverse_error")


def _power(x: torch.Tensor, p: float) -> torch.Tensor:
    # x ** 1 is x: pow(1) would copy the whole [B, T, C, H, W] error and add a multiply to the backward pass
    return x if p == 1 else x.pow(p)


def lp_error(pred: torch.Tensor, target: torch.Tensor, p: int = 1) -> torch.Tensor:
    """Mean |pred - target|^p over every dim after [B, T]; returns [B, T]."""
    return _power((pred - target).abs(), p).flatten(2).mean(-1)


def gradient_difference(pred: torch.Tensor, target: torch.Tensor, p: int = 1) -> torch.Tensor:
    """The gradient-difference term (Mathieu et al.; the paper's second and third sums):
    | |x_{i,j} - x_{i-1,j}| - |x~_{i,j} - x~_{i-1,j}| |^p plus the same along j, averaged over pixels.
    Inputs [B, T, C, H, W]; returns [B, T]."""
    def grads(x):
        return (x[..., 1:, :] - x[..., :-1, :]).abs(), (x[..., :, 1:] - x[..., :, :-1]).abs()

    (ti, tj), (pi, pj) = grads(target), grads(pred)
    return _power((ti - pi).abs(), p).flatten(2).mean(-1) + _power((tj - pj).abs(), p).flatten(2).mean(-1)


class ReconstructionLoss(LossModule):
    """L1 plus gradient-difference on the predicted frames and flow maps, summed over the horizon.

    Reads a [B, T] tensordict holding the targets ("frame", "flow") and the predictions (("pred", "frame"),
    ("pred", "flow")); returns loss_frame, loss_frame_gdl, loss_flow, loss_flow_gdl. `p_l1` and `p_gdl`
    are the paper's exponents lambda_1 and lambda_2 (1 in the paper); the terms are averaged over batch and
    pixels and summed over the T predicted steps (reduction="sum", the paper's sums) or averaged over them
    too (reduction="mean", the official code: then the loss scale does not depend on T).

    step_weighting="inverse_error" weighs each step's term by the inverse of its batch mean (detached), the
    weights normalized to average 1 over the T steps: the gradient of the mean over steps of log(error), as an
    average of per-frame PSNRs weighs the frames, at the scale of the plain mean. Near steps, whose errors are
    small, then count as much in relative terms as the far ones, where most of the error is what the context
    does not determine. "uniform" (the paper) weighs every step alike.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the targets and predictions."""

        frame: NestedKey = "frame"
        flow: NestedKey = "flow"
        pred_frame: NestedKey = ("pred", "frame")
        pred_flow: NestedKey = ("pred", "flow")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, *, p_l1: int = 1, p_gdl: int = 1, weight_l1: float = 1.0, weight_gdl: float = 1.0,
                 weight_flow: float = 1.0, reduction: str = "sum", step_weighting: str = "uniform") -> None:
        super().__init__()
        if reduction not in ("sum", "mean"):
            raise ValueError(f"reduction must be 'sum' or 'mean', got {reduction!r}")
        if step_weighting not in STEP_WEIGHTINGS:
            raise ValueError(f"step_weighting must be one of {STEP_WEIGHTINGS}, got {step_weighting!r}")
        self.reduction, self.step_weighting = reduction, step_weighting
        self.p_l1, self.p_gdl = p_l1, p_gdl
        self.weight_l1, self.weight_gdl, self.weight_flow = weight_l1, weight_gdl, weight_flow

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _reduce(self, error: torch.Tensor) -> torch.Tensor:
        """[B, T] errors -> the scalar term: weighted per step, then summed or averaged over T."""
        if self.step_weighting == "inverse_error":
            inverse = 1.0 / error.detach().mean(0).clamp_min(1e-8)  # [T]
            error = error * (inverse / inverse.mean())
        return error.mean(0).sum() if self.reduction == "sum" else error.mean()

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        k = self.tensor_keys
        out = {}
        for name, target_key, pred_key, w in (("frame", k.frame, k.pred_frame, 1.0),
                                              ("flow", k.flow, k.pred_flow, self.weight_flow)):
            target, pred = tensordict.get(target_key), tensordict.get(pred_key)
            out[f"loss_{name}"] = w * self.weight_l1 * self._reduce(lp_error(pred, target, self.p_l1))
            out[f"loss_{name}_gdl"] = w * self.weight_gdl * self._reduce(gradient_difference(pred, target, self.p_gdl))
        return TensorDict(out, batch_size=[])
