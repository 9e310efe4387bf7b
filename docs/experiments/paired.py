"""Paired comparison of two trained runs on the same held-out windows (K=5, T=20).

    python docs/experiments/paired.py RUN_A RUN_B [NUM_WINDOWS] [--actions closed_loop|given] [--noise SIGMA]

Prints the mean PSNR and SSIM of each and the paired difference A - B per window averaged over the 20 frames,
with a 95% interval. --actions closed_loop (default): each model's own closed loop (the actor's actions, or
a_(K-1) held without an actor); given: the true future actions (the counterfactual a planner asks for).
--noise SIGMA: the paper's ablation, N(0, SIGMA) on every action the models read (the same draws for both, as
recipes/evaluate.py's noise seeds 0, 1, 2: --seeds), the windows' differences averaged over the seeds.
"""

import argparse
import json

import torch

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr, ssim
from score import run_dataset  # docs/experiments/score.py, beside this script

torch.set_num_threads(1)
torch.set_flush_denormal(True)
K, T = 5, 20


def main(run_a: str, run_b: str, num_windows: int = 96, actions: str = "closed_loop", noise: float = 0.0,
         seeds: int = 3) -> dict:
    torch.manual_seed(0)  # a stochastic generator's latents: the same draws on every run of this script
    models = {name: load_run_model(name)[0] for name in (run_a, run_b)}
    scores = {name: {"psnr": [], "ssim": []} for name in models}
    draws = range(seeds) if noise > 0 else [None]
    with torch.no_grad():
        for seed in draws:
            generator = torch.Generator().manual_seed(seed) if seed is not None else None
            per_seed = {name: {"psnr": [], "ssim": []} for name in models}
            for w in iter_windows(run_dataset(run_a), "test", window=K + T, batch_size=16, max_windows=num_windows):
                ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
                given = fut["action"]
                if generator is not None:
                    n = torch.randn(w["action"].shape, generator=generator) * noise
                    ctx.set("action", ctx["action"] + n[:, :K])
                    given = given + n[:, K:]
                for name, model in models.items():
                    if actions == "given":
                        pred = model.rollout(ctx, T, "given", future_actions=given)["frame"]
                    else:
                        pred = model.rollout(ctx, T, "closed_loop")["frame"]
                    per_seed[name]["psnr"].append(psnr(pred, fut["frame"]).mean(1))
                    per_seed[name]["ssim"].append(ssim(pred, fut["frame"]).mean(1))
            for name in models:
                for metric in ("psnr", "ssim"):
                    scores[name][metric].append(torch.cat(per_seed[name][metric]))
    out: dict = {"actions": actions, "noise": noise, "seeds": len(draws)}
    for metric in ("psnr", "ssim"):
        a, b = (torch.stack(scores[r][metric]).mean(0) for r in (run_a, run_b))
        d = a - b
        out[metric] = {"a": a.mean().item(), "b": b.mean().item(), "a_minus_b": d.mean().item(),
                       "ci95": 1.96 * d.std().item() / len(d) ** 0.5, "windows": len(d)}
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_a")
    p.add_argument("run_b")
    p.add_argument("num_windows", nargs="?", type=int, default=96)
    p.add_argument("--actions", choices=("closed_loop", "given"), default="closed_loop")
    p.add_argument("--noise", type=float, default=0.0)
    p.add_argument("--seeds", type=int, default=3)
    a = p.parse_args()
    print(json.dumps(main(a.run_a, a.run_b, a.num_windows, a.actions, a.noise, a.seeds)))
