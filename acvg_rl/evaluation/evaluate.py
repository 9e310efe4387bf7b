"""Evaluate world models on held-out windows: PSNR and SSIM per predicted frame, action error."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn

from acvg_rl.evaluation.metrics import psnr, ssim


@torch.no_grad()
def evaluate(
    models: dict[str, tuple[nn.Module, str]],
    windows: Iterable[TensorDict],
    context: int,
    device: torch.device = torch.device("cpu"),
    keep_examples: int = 0,
) -> tuple[dict[str, dict[str, Any]], list[dict[str, torch.Tensor]]]:
    """Score each model (name -> (world model, action mode)) on the same [B, K+T] windows.

    Returns per model: psnr/ssim per predicted step (lists of T floats), their means over the horizon,
    the number of windows, and, where the model predicts actions, the squared action error per step and
    per action dimension, beside that of holding the last observed action (held_action_mse*). Also returns up to `keep_examples` windows with every model's prediction, for
    recordings and figures.
    """
    sums: dict[str, dict[str, torch.Tensor]] = {name: {} for name in models}
    held_se = 0  # the reference an actor must beat: holding the last observed action a_{K-1}
    count = 0
    examples: list[dict[str, torch.Tensor]] = []
    for window in windows:
        window = window.to(device)
        ctx = window[:, :context].select("frame", "flow", "action")
        future = window[:, context:]
        horizon = future.shape[1]
        count += window.shape[0]
        held = ctx["action"][:, -1:].expand_as(future["action"])
        held_se = held_se + (held - future["action"]).double().pow(2).sum(0)
        kept = len(examples) < keep_examples
        if kept:
            n = min(keep_examples - len(examples), window.shape[0])
            batch_examples = [{"context": ctx["frame"][i].cpu(), "truth": future["frame"][i].cpu(),
                               "action": window["action"][i].cpu()} for i in range(n)]
        for name, (model, mode) in models.items():
            model.eval()
            pred = model.rollout(ctx, horizon, action_mode=mode)
            s = sums[name]
            for key, value in (("psnr", psnr(pred["frame"], future["frame"])),
                               ("ssim", ssim(pred["frame"], future["frame"]))):
                s[key] = s.get(key, 0) + value.double().sum(0)
            if mode == "closed_loop" and getattr(model, "has_actor", False):
                err = (pred["action"] - future["action"]).double().pow(2)
                s["action_se"] = s.get("action_se", 0) + err.sum(0)  # [T, m]
            if kept:
                for i, ex in enumerate(batch_examples):
                    ex[name] = pred["frame"][i].cpu()
                    if mode == "closed_loop" and getattr(model, "has_actor", False):
                        ex[f"{name}_action"] = pred["action"][i].cpu()
        if kept:
            examples.extend(batch_examples)
    if count == 0:
        raise ValueError("no evaluation window: the split is empty or shorter than context + horizon")
    results = {}
    for name, s in sums.items():
        r: dict[str, Any] = {"num_windows": count, "action_mode": models[name][1]}
        for key in ("psnr", "ssim"):
            per_step = (s[key] / count).tolist()
            r[f"{key}_per_step"] = per_step
            r[key] = sum(per_step) / len(per_step)
        if "action_se" in s:
            se = s["action_se"] / count
            r["action_mse_per_step"] = se.mean(-1).tolist()
            r["action_mse_per_dim"] = se.mean(0).tolist()
            r["action_mse"] = float(se.mean())
            held = held_se / count
            r["held_action_mse_per_step"] = held.mean(-1).tolist()
            r["held_action_mse"] = float(held.mean())
        results[name] = r
    return results, examples
