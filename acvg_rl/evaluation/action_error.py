"""Squared error of predicted vs true normalized actions, per window, step and action dimension."""

from __future__ import annotations

import torch


def action_squared_error(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(pred - target)^2 of [B, T, m] actions -> [B, T, m] (float64, for exact sums over many windows)."""
    if pred.shape != target.shape:
        raise ValueError(f"action error: predicted {list(pred.shape)} vs true {list(target.shape)}")
    return (pred.double() - target.double()).pow(2)


def held_action(context_actions: torch.Tensor, horizon: int) -> torch.Tensor:
    """The reference an actor must beat: the last observed action a_{K-1} held for `horizon` steps."""
    return context_actions[:, -1:].expand(-1, horizon, -1)
