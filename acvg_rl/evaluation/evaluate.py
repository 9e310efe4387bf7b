"""Run world models on held-out windows and collect every metric per window and predicted frame.

A *condition* is one model run one way: closed_loop (the actor's actions; models without an actor hold
a_{K-1}), fixed (a_{K-1} held) or given (the true future actions: the oracle). All conditions see the same
windows, so their per-window numbers can be compared pairwise.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from acvg_rl.evaluation.action_error import action_squared_error, held_action
from acvg_rl.evaluation.fvd import I3D_MIN_FRAMES, FrechetVideoDistance, frechet_distance
from acvg_rl.evaluation.metric_suite import MetricSuite
from acvg_rl.world_model.model import ACVGWorldModel


@dataclass(frozen=True)
class Condition:
    """`model` (a key of the models dict) rolled out with `mode`."""

    model: str
    mode: str


@dataclass
class Collected:
    """Per-window numbers of one pass over the windows.

    frame[cond][metric]: [N, T]; action_se[cond]: [N, T, m] (conditions whose actions are the actor's);
    held_action_se: [N, T, m]; fvd[cond]: FVD over all windows (float) where computed."""

    frame: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    action_se: dict[str, np.ndarray] = field(default_factory=dict)
    held_action_se: np.ndarray | None = None
    fvd: dict[str, float] = field(default_factory=dict)
    examples: list[dict[str, torch.Tensor]] = field(default_factory=list)
    num_windows: int = 0


def own_mode(model: ACVGWorldModel) -> str:
    """How a model runs by itself: closed loop with its actor, else the last observed action held."""
    return "closed_loop" if model.has_actor else "fixed"


@torch.no_grad()
def collect(
    models: dict[str, ACVGWorldModel],
    conditions: dict[str, Condition],
    windows: Iterable[TensorDict],
    context: int,
    metrics: MetricSuite,
    device: torch.device = torch.device("cpu"),
    action_noise: float = 0.0,
    noise_seed: int = 0,
    keep_examples: int = 0,
    progress: bool = False,
    desc: str = "evaluating",
    total: int | None = None,
) -> Collected:
    """Score every condition on the same [B, K+T] windows.

    action_noise > 0 adds N(0, action_noise) to the actions the models *receive* (the context actions and,
    in mode given, the future actions), one draw per window shared by all conditions; the true actions the
    errors are measured against, and the held-action reference, stay clean.
    """
    out = Collected()
    frame: dict[str, dict[str, list[np.ndarray]]] = {c: {m: [] for m in metrics.frame} for c in conditions}
    action_se: dict[str, list[np.ndarray]] = {}
    held_se: list[np.ndarray] = []
    horizon = None
    fvd = {c: FrechetVideoDistance(metrics.fvd) for c in conditions} if metrics.fvd is not None else {}
    generator = torch.Generator().manual_seed(noise_seed)
    for model in models.values():
        model.eval()
    for window in tqdm(windows, desc=desc, unit="batch", total=total, disable=not progress, leave=False):
        window = window.to(device)
        ctx = window[:, :context].select("frame", "flow", "action")
        future = window[:, context:]
        horizon = future.shape[1]
        true_actions = future["action"]
        inputs, given = ctx, true_actions
        if action_noise > 0:
            noise = torch.randn((*window["action"].shape,), generator=generator) * action_noise
            noise = noise.to(device, window["action"].dtype)
            inputs = ctx.clone()
            inputs.set("action", ctx["action"] + noise[:, :context])
            given = true_actions + noise[:, context:]
        out.num_windows += window.shape[0]
        held_se.append(action_squared_error(held_action(ctx["action"], horizon), true_actions).cpu().numpy())
        kept = len(out.examples) < keep_examples
        if kept:
            n = min(keep_examples - len(out.examples), window.shape[0])
            batch_examples = [{"context": ctx["frame"][i].cpu(), "truth": future["frame"][i].cpu(),
                               "action": window["action"][i].cpu()} for i in range(n)]
        for cname, cond in conditions.items():
            model = models[cond.model]
            pred = model.rollout(inputs, horizon, action_mode=cond.mode,
                                 future_actions=given if cond.mode == "given" else None)
            for mname, fn in metrics.frame.items():
                frame[cname][mname].append(fn(pred["frame"], future["frame"]).double().cpu().numpy())
            actor_actions = cond.mode == "closed_loop" and model.has_actor
            if actor_actions and metrics.action_error:
                action_se.setdefault(cname, []).append(
                    action_squared_error(pred["action"], true_actions).cpu().numpy())
            if cname in fvd and horizon >= I3D_MIN_FRAMES:
                fvd[cname].update(pred["frame"], future["frame"])
            if kept:
                for i, ex in enumerate(batch_examples):
                    ex[cname] = pred["frame"][i].cpu()
                    if model.action_conditioned:  # the actions it was given or predicted (others ignore them)
                        ex[f"{cname}_action"] = pred["action"][i].cpu()
        if kept:
            out.examples.extend(batch_examples)
    if out.num_windows == 0:
        raise ValueError("no evaluation window: the split is empty or its clips are shorter than one window")
    out.frame = {c: {m: np.concatenate(v) for m, v in ms.items()} for c, ms in frame.items()}
    out.action_se = {c: np.concatenate(v) for c, v in action_se.items()}
    out.held_action_se = np.concatenate(held_se)
    for cname, acc in fvd.items():
        if acc.real and out.num_windows >= 2:
            out.fvd[cname] = acc.compute()
    return out


__all__ = ["Collected", "Condition", "collect", "frechet_distance", "own_mode"]
