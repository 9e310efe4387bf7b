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

from acvg_rl.data.dataset import iter_windows, load_storage, window_starts
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr

torch.set_num_threads(1)
torch.set_flush_denormal(True)
K, T = 5, 20


def fit_linear_predictor(dataset: str) -> torch.Tensor:
    """W [K*A + 1, T*A]: future actions = [past actions, 1] @ W, least squares over all training windows."""
    storage = load_storage(dataset, "train")
    rows = storage.get(slice(None))
    actions = rows.get("action").as_subclass(torch.Tensor).double()
    starts = torch.tensor(window_starts(dataset, "train", window=1), dtype=torch.long)  # every row
    clip = rows.get("clip").as_subclass(torch.Tensor)
    # windows of K + T rows that stay within one clip
    last = starts + K + T - 1
    ok = last < len(clip)
    starts = starts[ok]
    ok = clip[starts] == clip[starts + K + T - 1]
    starts = starts[ok]
    idx = starts[:, None] + torch.arange(K + T)
    win = actions[idx]  # [N, K+T, A]
    x = torch.cat([win[:, :K].flatten(1), torch.ones(len(win), 1, dtype=win.dtype)], 1)
    y = win[:, K:].flatten(1)
    return torch.linalg.lstsq(x, y).solution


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
            past = ctx["action"].double().flatten(1)
            linear = (torch.cat([past, torch.ones(len(past), 1, dtype=past.dtype)], 1) @ weights)
            linear = linear.reshape(fut["action"].shape).float().clamp(-1, 1)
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
    print(json.dumps(main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 96)))
