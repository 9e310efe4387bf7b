"""Paired comparison of two trained runs in closed loop on the same held-out windows (K=5, T=20).

    python docs/experiments/paired.py RUN_A RUN_B [NUM_WINDOWS]

Prints the mean PSNR and SSIM of each (its own closed loop: the actor's actions, or a_(K-1) held without an
actor) and the paired difference A - B per window averaged over the 20 frames, with a 95% interval.
"""

import json
import sys

import torch

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr, ssim
from score import run_dataset  # docs/experiments/score.py, beside this script

torch.set_num_threads(1)
torch.set_flush_denormal(True)
K, T = 5, 20


def main(run_a: str, run_b: str, num_windows: int = 96) -> dict:
    models = {name: load_run_model(name)[0] for name in (run_a, run_b)}
    scores = {name: {"psnr": [], "ssim": []} for name in models}
    with torch.no_grad():
        for w in iter_windows(run_dataset(run_a), "test", window=K + T, batch_size=16, max_windows=num_windows):
            ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
            for name, model in models.items():
                pred = model.rollout(ctx, T, "closed_loop")["frame"]
                scores[name]["psnr"].append(psnr(pred, fut["frame"]).mean(1))
                scores[name]["ssim"].append(ssim(pred, fut["frame"]).mean(1))
    out: dict = {}
    for metric in ("psnr", "ssim"):
        a, b = torch.cat(scores[run_a][metric]), torch.cat(scores[run_b][metric])
        d = a - b
        out[metric] = {"a": a.mean().item(), "b": b.mean().item(), "a_minus_b": d.mean().item(),
                       "ci95": 1.96 * d.std().item() / len(d) ** 0.5, "windows": len(d)}
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 96)))
