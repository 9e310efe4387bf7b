"""How well can the future actions be predicted from what an actor sees? A reference for the actor's target.

    python docs/experiments/action_predictability.py RUN_DIR [--steps 2000] [--frames 2] [--windows 96]

The actor must guess the driver's next 20 actions from the K=5 observed frames and actions (and its own
imagined frames). This trains, on every training window of the run's dataset (stride 1), a predictor built
for that alone and far better fed than the actor: a small CNN on the last `--frames` true context frames (and
their differences) plus the 5 past actions, predicting all 20 future actions at once as a correction to the
least-squares linear predictor from the past actions (so it starts at, and can only improve on, that
predictor). AdamW, batch 64, up to `--steps` steps, MSE on normalized actions; the last 10% of the training
clips are held out for early stopping (the weights with the lowest validation error are kept, checked every
100 steps).

Then, on the held-out windows `action_ceiling.py` and `score.py` use (the first `--windows` test windows), it
reports the action MSE (overall and per dimension) of holding a_(K-1), of the linear predictor and of the CNN,
and rolls the run's model out with each one's actions (`given`, open loop) to give the share of the oracle gap
(true minus held) each wins. One JSON line; two threads.

If a predictor that reads the true context frames, trained for many passes over every training window (the
actor phase draws 450 x 8 = 3,600 windows), cannot win half of the gap, the actor (which reads the same context and its own blurred imagined frames) will
not either: what is left is what the context does not show (the driver's random speed and heading drifts, a
marker doorway seen before the context, its random choices at junctions).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torch import nn

from acvg_rl.data.dataset import iter_windows, load_storage
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr
from action_ceiling import K, T, fit_linear, windows_in_clips  # this folder: the linear predictor they share


def training_windows(dataset: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every training window of K+T rows inside one clip: (frames uint8 [N_rows, 3, H, W], actions [N_rows, A],
    window starts [N])."""
    rows = load_storage(dataset, "train").get(slice(None))
    frames = rows.get("frame").as_subclass(torch.Tensor).clone()
    actions = rows.get("action").as_subclass(torch.Tensor).float().clone()
    return frames, actions, windows_in_clips(rows.get("clip").as_subclass(torch.Tensor), K + T)


def linear_prediction(weights: torch.Tensor, past: torch.Tensor) -> torch.Tensor:
    x = torch.cat([past.flatten(1), torch.ones(len(past), 1)], 1)
    return (x @ weights).reshape(len(past), T, -1)


class ActionForecaster(nn.Module):
    """CNN on the last `frames` context frames and their differences + the past actions -> a correction of
    the linear prediction of the T future actions."""

    def __init__(self, frames: int, action_dim: int, size: int) -> None:
        super().__init__()
        c = 3 * (2 * frames - 1)
        layers, width = [], c
        for out in (32, 64, 64, 128):
            layers += [nn.Conv2d(width, out, 3, stride=2, padding=1), nn.GroupNorm(8, out), nn.GELU()]
            width = out
        self.cnn = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(4), nn.Flatten())
        self.head = nn.Sequential(nn.Dropout(0.3), nn.Linear(128 * 16 + K * action_dim + T * action_dim, 512),
                                  nn.GELU(), nn.Dropout(0.3), nn.Linear(512, T * action_dim))
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)
        self.frames = frames

    def forward(self, frames: torch.Tensor, past: torch.Tensor, linear: torch.Tensor) -> torch.Tensor:
        """frames [B, K, 3, H, W] in [-1, 1], past [B, K, A], linear [B, T, A] -> [B, T, A]."""
        last = frames[:, -self.frames:]
        x = torch.cat([last.flatten(1, 2), (last[:, 1:] - last[:, :-1]).flatten(1, 2)], 1)
        z = torch.cat([self.cnn(x), past.flatten(1), linear.flatten(1)], 1)
        return linear + self.head(z).reshape(linear.shape)


def main() -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--windows", type=int, default=96)
    ap.add_argument("--batch", type=int, default=64)
    args = ap.parse_args()
    torch.set_num_threads(2)
    torch.manual_seed(0)
    model, _ = load_run_model(args.run)
    dataset = str(OmegaConf.load(Path(args.run) / "config.yaml").data.dataset_dir)
    frames, actions, all_starts = training_windows(dataset)
    cut = all_starts[int(0.9 * len(all_starts))]  # windows of the last 10% of rows (whole clips but one) validate
    starts, val = all_starts[all_starts + K + T <= cut], all_starts[all_starts >= cut]
    weights = fit_linear(actions, starts).float()

    def batch(pick: torch.Tensor):
        idx = pick[:, None] + torch.arange(K + T)
        win = actions[idx]
        return frames[idx[:, :K]].float() / 127.5 - 1, win[:, :K], win[:, K:]

    def val_error() -> float:
        net.eval()
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            errs = [(net(c, p, linear_prediction(weights, p)).float() - f).pow(2).mean(1)
                    for c, p, f in (batch(val[i:i + 256]) for i in range(0, len(val), 256))]
        net.train()
        return torch.cat(errs).mean().item()

    net = ActionForecaster(args.frames, actions.shape[1], frames.shape[-1])
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-2)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, 1e-3, total_steps=args.steps, pct_start=0.05)
    best = (val_error(), 0, {k: v.clone() for k, v in net.state_dict().items()})
    tic = time.perf_counter()
    for step in range(1, args.steps + 1):
        ctx, past, future = batch(starts[torch.randint(len(starts), (args.batch,))])
        with torch.autocast("cpu", dtype=torch.bfloat16):
            pred = net(ctx, past, linear_prediction(weights, past))
        loss = (pred.float() - future).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if step % 100 == 0 and (err := val_error()) < best[0]:
            best = (err, step, {k: v.clone() for k, v in net.state_dict().items()})
    train_seconds = time.perf_counter() - tic
    net.load_state_dict(best[2])
    net.eval()
    held_mse, lin_mse, cnn_mse, scores = [], [], [], {m: [] for m in ("held", "linear", "cnn", "true")}
    with torch.no_grad():
        for w in iter_windows(dataset, "test", window=K + T, batch_size=16, max_windows=args.windows):
            ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
            past, future = ctx["action"], fut["action"]
            held = past[:, -1:].expand_as(future)
            lin = linear_prediction(weights, past).clamp(-1, 1)
            cnn = net(ctx["frame"], past, linear_prediction(weights, past)).clamp(-1, 1)
            for name, acts, store in (("held", held, held_mse), ("linear", lin, lin_mse), ("cnn", cnn, cnn_mse)):
                store.append((acts - future).pow(2).mean(1))
            for name, acts in (("held", held), ("linear", lin), ("cnn", cnn), ("true", future)):
                pred = model.rollout(ctx, T, "given", future_actions=acts)
                scores[name].append(psnr(pred["frame"], fut["frame"]).mean(1))
    p = {m: torch.cat(v) for m, v in scores.items()}
    gap = (p["true"] - p["held"]).mean().item()
    out = {"run": args.run, "steps": args.steps, "best_step": best[1], "validation_mse": best[0],
           "frames": args.frames, "train_windows": len(starts), "validation_windows": len(val),
           "train_seconds": round(train_seconds, 1), "oracle_gap": gap}
    for name, store in (("held", held_mse), ("linear", lin_mse), ("cnn", cnn_mse)):
        err = torch.cat(store)
        out[name] = {"action_mse": err.mean().item(), "action_mse_per_dim": err.mean(0).tolist(),
                     "psnr": p[name].mean().item(), "share": (p[name] - p["held"]).mean().item() / gap}
    out["true"] = {"psnr": p["true"].mean().item()}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
