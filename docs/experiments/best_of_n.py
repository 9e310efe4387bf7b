"""A stochastic run's single-sample scores beside its best of N samples, on the same held-out windows (K=5, T=20).

    python docs/experiments/best_of_n.py RUN_DIR [NUM_WINDOWS] [--samples N] [--actions closed_loop|given]

Each window is rolled out N times (seeded: torch.manual_seed(0) once); prints one JSON line with, over windows:
the first sample's PSNR, SSIM and gradient ratio (mean over the 20 frames, and at t=20) - the model's score -
and, labelled best-of-N, those of the sample with the highest mean PSNR per window (an oracle that picks with
the true future: the spread of the samples, not a score a user gets). A deterministic run gives N equal samples.
"""

import argparse
import json

import torch

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import gradient_ratio, psnr, ssim
from score import run_dataset  # docs/experiments/score.py, beside this script

torch.set_num_threads(1)
torch.set_flush_denormal(True)
K, T = 5, 20


def main(run: str, num_windows: int = 96, samples: int = 4, actions: str = "closed_loop") -> dict:
    torch.manual_seed(0)
    model = load_run_model(run)[0]
    rows = {"single": [], f"best_of_{samples}": []}
    with torch.no_grad():
        for w in iter_windows(run_dataset(run), "test", window=K + T, batch_size=16, max_windows=num_windows):
            ctx, truth = w[:, :K].select("frame", "flow", "action"), w[:, K:]["frame"]
            scored = []
            for _ in range(samples):
                if actions == "given":
                    pred = model.rollout(ctx, T, "given", future_actions=w[:, K:]["action"])["frame"]
                else:
                    pred = model.rollout(ctx, T, "closed_loop")["frame"]
                scored.append(torch.stack([psnr(pred, truth), ssim(pred, truth), gradient_ratio(pred, truth)], -1))
            scored = torch.stack(scored)  # [N, B, T, 3]
            rows["single"].append(scored[0])
            best = scored[..., 0].mean(-1).argmax(0)  # per window, the sample of highest mean PSNR
            rows[f"best_of_{samples}"].append(scored[best, torch.arange(len(best))])
    out: dict = {"run": run, "samples": samples, "actions": actions}
    for label, parts in rows.items():
        x = torch.cat(parts)  # [windows, T, 3]
        out[label] = {m: {"mean": x[..., i].mean().item(), "t20": x[:, -1, i].mean().item(),
                          "ci95": 1.96 * x[..., i].mean(1).std().item() / len(x) ** 0.5}
                      for i, m in enumerate(("psnr", "ssim", "gradient_ratio"))}
        out[label]["windows"] = len(x)
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("num_windows", nargs="?", type=int, default=96)
    p.add_argument("--samples", type=int, default=4)
    p.add_argument("--actions", choices=("closed_loop", "given"), default="closed_loop")
    a = p.parse_args()
    print(json.dumps(main(a.run, a.num_windows, a.samples, a.actions)))
