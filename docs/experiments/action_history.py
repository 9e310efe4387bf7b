"""Would a longer action history let an actor win more of the oracle gap? Linear predictors from P past actions.

    python docs/experiments/action_history.py RUN_DIR [P ...]      # default P = 5 10 15 20

For each P, fits on every training window (stride 1) the least-squares linear predictor of the T=20 future
actions from the last P actions (`action_ceiling.fit_linear`). The held-out windows are the evaluation's
(`window_starts`, K=5, T=20) that have at least max(P) - K rows of their clip before them, so every P is scored
on the same windows; on those, the run's model (its generator reads the same K=5 context frames every time)
is rolled out with the held a_(K-1), the true future actions and each predictor's actions. Prints one JSON
line: per P, the action MSE (per dimension too) and PSNR, and the share of the oracle gap (true minus held)
the predictor wins. One thread, float32.
"""

import json
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from acvg_rl.data.dataset import load_storage, window_starts
from acvg_rl.data.transforms import WindowToModelInputs
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from action_ceiling import K, T, fit_linear, linear_actions, windows_in_clips  # noqa: E402


def main(run: str, pasts: tuple[int, ...] = (5, 10, 15, 20)) -> dict:
    torch.manual_seed(0)
    model, _ = load_run_model(run)
    dataset = str(OmegaConf.load(Path(run) / "config.yaml").data.dataset_dir)
    train = load_storage(dataset, "train").get(slice(None))
    train_actions = train.get("action").as_subclass(torch.Tensor)
    train_clip = train.get("clip").as_subclass(torch.Tensor)
    weights = {p: fit_linear(train_actions, windows_in_clips(train_clip, p + T), past=p) for p in pasts}

    storage = load_storage(dataset, "test")
    rows = storage.get(slice(None))
    actions, clip = rows.get("action").as_subclass(torch.Tensor), rows.get("clip").as_subclass(torch.Tensor)
    history = max(pasts) - K
    starts = torch.tensor([s for s in window_starts(dataset, "test", window=K + T)
                           if s - history >= 0 and clip[s - history] == clip[s]])
    to_inputs = WindowToModelInputs(K + T)
    modes = ("held", "true") + tuple(f"linear_{p}" for p in pasts)
    p_psnr, sq_err = {m: [] for m in modes}, {m: [] for m in modes}
    with torch.no_grad():
        for batch in starts.split(16):
            w = to_inputs(storage.get((batch[:, None] + torch.arange(K + T)).flatten()).clone()).reshape(-1, K + T)
            ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
            given = {"held": ctx["action"][:, -1:].expand_as(fut["action"]), "true": fut["action"]}
            for p in pasts:
                given[f"linear_{p}"] = linear_actions(weights[p], actions[batch[:, None] + torch.arange(K - p, K)])
            for m, future in given.items():
                frames = model.rollout(ctx, T, "given", future_actions=future)["frame"]
                p_psnr[m].append(psnr(frames, fut["frame"]).mean(1))
                sq_err[m].append((future - fut["action"]).pow(2).mean(1))
    p_psnr = {m: torch.cat(v) for m, v in p_psnr.items()}
    gap = (p_psnr["true"] - p_psnr["held"]).mean().item()
    out = {"windows": len(starts), "oracle_gap": gap}
    for m in modes:
        err = torch.cat(sq_err[m])
        out[m] = {"psnr": p_psnr[m].mean().item(), "action_mse": err.mean().item(),
                  "action_mse_per_dim": err.mean(0).tolist(),
                  "share": (p_psnr[m] - p_psnr["held"]).mean().item() / gap if gap > 0 else float("nan")}
    return out


if __name__ == "__main__":
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    pasts = tuple(int(p) for p in sys.argv[2:]) or (5, 10, 15, 20)
    print(json.dumps(main(sys.argv[1], pasts)))
