"""Per-window numbers -> means per predicted frame and over the horizon, with 95% intervals."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from acvg_rl.evaluation.evaluate import Collected
from acvg_rl.evaluation.intervals import mean_ci, share_ci


def _pairs(low: np.ndarray, high: np.ndarray) -> list[list[float]]:
    return [[float(a), float(b)] for a, b in zip(np.atleast_1d(low), np.atleast_1d(high))]


def _describe(samples: np.ndarray, key: str, out: dict[str, Any]) -> None:
    """samples [N, T]: key_per_step, key_ci95_per_step, key (mean over the horizon), key_ci95."""
    mean, low, high = mean_ci(samples)
    out[f"{key}_per_step"] = mean.tolist()
    out[f"{key}_ci95_per_step"] = _pairs(low, high)
    m, lo, hi = mean_ci(samples.mean(1))
    out[key], out[f"{key}_ci95"] = float(m), [float(lo), float(hi)]


def summarise_condition(col: Collected, cname: str, mode: str) -> dict[str, Any]:
    """One condition's summary: every frame metric, FVD, and the actor's action error beside holding a_{K-1}."""
    r: dict[str, Any] = {"num_windows": col.num_windows, "action_mode": mode}
    for metric, x in col.frame[cname].items():
        _describe(x, metric, r)
    if cname in col.fvd:
        r["fvd"] = col.fvd[cname]
    if cname in col.action_se:
        se, held = col.action_se[cname], col.held_action_se
        _describe(se.mean(-1), "action_mse", r)
        r["action_mse_per_dim"] = se.mean((0, 1)).tolist()
        _describe(held.mean(-1), "held_action_mse", r)
        r["held_action_mse_per_dim"] = held.mean((0, 1)).tolist()
        _describe(se.mean(-1) - held.mean(-1), "action_mse_minus_held", r)  # paired: < 0 means the actor helps
    return r


def action_effect(col: Collected, closed: str | None, held: str, oracle: str) -> dict[str, Any]:
    """The oracle gap (true future actions minus the last action held) per metric, per frame and over the
    horizon with paired 95% intervals, and, where there is an actor (`closed`), the share of that gap its
    own actions win: (closed - held) / (oracle - held), with a paired bootstrap interval."""
    out: dict[str, Any] = {}
    for metric in col.frame[held]:
        h, o = col.frame[held][metric], col.frame[oracle][metric]
        r: dict[str, Any] = {}
        _describe(o - h, "gap", r)
        if closed is not None:
            won = col.frame[closed][metric] - h
            _describe(won, "won", r)
            # A share of a gap whose 95% interval reaches 0 is a ratio of noise (seen as "906%"): undefined.
            share, low, high = share_ci(won, o - h)
            noise = np.array([lo <= 0 for lo, _ in r["gap_ci95_per_step"]])
            share, low, high = (np.where(noise, np.nan, x) for x in (share, low, high))
            r["share_per_step"], r["share_ci95_per_step"] = share.tolist(), _pairs(low, high)
            share, low, high = share_ci(won.mean(1), (o - h).mean(1))
            if r["gap_ci95"][0] <= 0:
                share = low = high = math.nan
                r["share_undefined"] = "the oracle gap's 95% interval reaches 0"
            r["share"], r["share_ci95"] = float(share), [float(low), float(high)]
        out[metric] = r
    if held in col.fvd and oracle in col.fvd:
        gap = col.fvd[oracle] - col.fvd[held]
        r = {"gap": gap}
        if closed is not None and closed in col.fvd:
            r["share"] = (col.fvd[closed] - col.fvd[held]) / gap if gap != 0 else math.nan
        out["fvd"] = r
    return out


def summarise_over_seeds(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Summaries of the same condition under several noise seeds -> per-step and horizon means with 95%
    intervals over the seeds (what the paper's noisy-action figures show)."""
    out: dict[str, Any] = {"num_seeds": len(per_seed), "num_windows": per_seed[0]["num_windows"],
                           "action_mode": per_seed[0]["action_mode"]}
    metrics = [k[: -len("_per_step")] for k in per_seed[0] if k.endswith("_per_step") and "_ci95" not in k]
    for metric in metrics:
        curves = np.array([s[f"{metric}_per_step"] for s in per_seed])  # [S, T]
        mean, low, high = mean_ci(curves)
        out[f"{metric}_per_step"], out[f"{metric}_ci95_per_step"] = mean.tolist(), _pairs(low, high)
        m, lo, hi = mean_ci(np.array([s[metric] for s in per_seed]))
        out[metric], out[f"{metric}_ci95"] = float(m), [float(lo), float(hi)]
    if all("fvd" in s for s in per_seed):
        m, lo, hi = mean_ci(np.array([s["fvd"] for s in per_seed]))
        out["fvd"], out["fvd_ci95"] = float(m), [float(lo), float(hi)]
    return out
