"""How much of the oracle gap can an action predictor win on this data? A reference for the actor.

    python docs/experiments/action_ceiling.py RUN_DIR [NUM_WINDOWS]

Fits, on every training window (stride 1), the least-squares linear predictor of the T=20 future actions
from the K=5 past ones (plus a bias): the best any predictor can do that reads past actions only, linearly.
Then, on the same held-out windows as `score.py` (the first NUM_WINDOWS=96 test windows), rolls the run's
model out with (a) the held a_(K-1), (b) its actor in closed loop, (c) the linear predictor's actions,
(d) the true future actions, (e) blends `lam * true + (1 - lam) * held` for lam in 0.25, 0.5, 0.75 (how
low an action error must go to win a given share), and (f) per action dimension d (RoAM and EgoCorridor:
0 = forward speed v, 1 = turn rate w): the true future of d alone (`true_dim{d}`, the other dimensions held),
and the actor's closed-loop actions of d alone replayed (`closed_dim{d}`): which dimension the gap comes from,
and how much of each the actor wins. Prints one JSON line: action MSE (also per action
dimension) and PSNR for each, and the share of the oracle gap (true minus held) that each wins. One thread,
float32.
"""

import json
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from acvg_rl.data.dataset import iter_windows, load_storage
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr

K, T = 5, 20


def windows_in_clips(clip: torch.Tensor, length: int) -> torch.Tensor:
    """Start rows of every window of `length` rows that stays within one clip (clip ids per row)."""
    starts = torch.arange(max(len(clip) - length + 1, 0))
    return starts[clip[starts] == clip[starts + length - 1]]


def fit_linear(actions: torch.Tensor, starts: torch.Tensor, past: int = K) -> torch.Tensor:
    """W [past*A + 1, T*A] (float64): future actions = [past actions, 1] @ W, least squares over the windows
    of past + T rows starting at `starts` in `actions` [N, A]."""
    win = actions[starts[:, None] + torch.arange(past + T)].double()  # [N, past+T, A]
    x = torch.cat([win[:, :past].flatten(1), torch.ones(len(win), 1, dtype=win.dtype)], 1)
    return torch.linalg.lstsq(x, win[:, past:].flatten(1)).solution


def linear_actions(weights: torch.Tensor, past: torch.Tensor) -> torch.Tensor:
    """The predictor `weights` (from `fit_linear`) applied to past actions [B, P, A]: the T future actions
    [B, T, A], float32, clamped to the action range [-1, 1]."""
    x = past.double().flatten(1)
    pred = torch.cat([x, torch.ones(len(x), 1, dtype=x.dtype)], 1) @ weights
    return pred.reshape(len(past), T, -1).float().clamp(-1, 1)


def fit_linear_predictor(dataset: str) -> torch.Tensor:
    """`fit_linear` over all training windows of `dataset`."""
    rows = load_storage(dataset, "train").get(slice(None))
    actions = rows.get("action").as_subclass(torch.Tensor)
    return fit_linear(actions, windows_in_clips(rows.get("clip").as_subclass(torch.Tensor), K + T))


def main(run: str, num_windows: int = 96) -> dict:
    torch.manual_seed(0)
    model, record = load_run_model(run)
    dataset = str(OmegaConf.load(Path(run) / "config.yaml").data.dataset_dir)
    weights = fit_linear_predictor(dataset)
    blends = (0.25, 0.5, 0.75)
    dims = range(model.action_dim)
    modes = (("held", "closed", "linear", "true") + tuple(f"blend_{lam}" for lam in blends)
             + tuple(f"{src}_dim{d}" for src in ("true", "closed") for d in dims))
    p = {m: [] for m in modes}
    se = {m: [] for m in modes}
    with torch.no_grad():
        for w in iter_windows(dataset, "test", window=K + T, batch_size=16, max_windows=num_windows):
            ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
            linear = linear_actions(weights, ctx["action"])
            preds = {"held": model.rollout(ctx, T, "fixed"), "closed": model.rollout(ctx, T, "closed_loop"),
                     "linear": model.rollout(ctx, T, "given", future_actions=linear),
                     "true": model.rollout(ctx, T, "given", future_actions=fut["action"])}
            held = ctx["action"][:, -1:].expand_as(fut["action"])
            for lam in blends:
                mix = lam * fut["action"] + (1 - lam) * held
                preds[f"blend_{lam}"] = model.rollout(ctx, T, "given", future_actions=mix)
            for src, actions in (("true", fut["action"]), ("closed", preds["closed"]["action"])):
                for d in dims:
                    one = held.clone()
                    one[..., d] = actions[..., d]
                    preds[f"{src}_dim{d}"] = model.rollout(ctx, T, "given", future_actions=one)
            for m, pred in preds.items():
                p[m].append(psnr(pred["frame"], fut["frame"]).mean(1))
                se[m].append((pred["action"] - fut["action"]).pow(2).mean(1))  # [B, A]
    p = {m: torch.cat(v) for m, v in p.items()}
    gap = (p["true"] - p["held"]).mean().item()
    out = {}
    for m in modes:
        err = torch.cat(se[m])
        out[m] = {"psnr": p[m].mean().item(), "action_mse": err.mean().item(),
                  "action_mse_per_dim": err.mean(0).tolist(),
                  "share": (p[m] - p["held"]).mean().item() / gap if gap > 0 else float("nan")}
    out["oracle_gap"] = gap
    return out


if __name__ == "__main__":
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 96)))
