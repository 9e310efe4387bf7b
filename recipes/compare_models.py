"""Compare trained runs (and the copy-last / linear references) on the same held-out windows.

    python recipes/compare_models.py --dataset datasets/ego_corridor_64px_20000f_s1 \
        --runs runs/acvg runs/acvg_fa runs/mcnet --horizon 20 --out comparison

Writes OUT/comparison.json and OUT/metrics_per_frame.png (PSNR, SSIM and action error per predicted
frame, the paper's Fig. 3 layout) and prints a table. Models with an actor run closed loop, the others
hold the last observed action. --action-noise 0.2 repeats the paper's noisy-action study.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from acvg_rl.data.dataset import iter_windows, read_metadata
from acvg_rl.evaluation.evaluate import evaluate
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.models.registry import build_world_model
from acvg_rl.reporting.plots import plot_metrics_per_frame


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", required=True, help="a built dataset folder")
    p.add_argument("--runs", nargs="+", required=True, help="run folders (or their model.pt)")
    p.add_argument("--split", default="test")
    p.add_argument("--context", type=int, default=5)
    p.add_argument("--horizon", type=int, default=20)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--max-windows", type=int, default=None)
    p.add_argument("--action-noise", type=float, default=0.0)
    p.add_argument("--references", nargs="*", default=["copy_last", "linear"])
    p.add_argument("--out", default="comparison")
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    device = torch.device(args.device)
    metadata = read_metadata(args.dataset)
    models = {}
    for run in args.runs:
        model, record = load_run_model(run, device)
        label = record["model_name"] if record["model_name"] not in models else Path(run).name
        models[label] = (model, "closed_loop" if model.has_actor else "fixed")
    for ref in args.references:
        models[ref] = (build_world_model(ref, metadata["image_size"][0], metadata["action_dim"]).to(device), "fixed")
    windows = iter_windows(args.dataset, args.split, window=args.context + args.horizon, batch_size=args.batch_size,
                           max_windows=args.max_windows, action_noise=args.action_noise, noise_seed=args.seed)
    results, _ = evaluate(models, windows, args.context, device)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"dataset": str(args.dataset), "split": args.split, "context": args.context, "horizon": args.horizon,
              "action_noise": args.action_noise, "results": results}
    (out / "comparison.json").write_text(json.dumps(report, indent=1))
    plot_metrics_per_frame(results, out / "metrics_per_frame.png")
    print(f"{'model':<12}{'mode':<13}{'PSNR (dB)':>10}{'SSIM':>8}{'action MSE':>12}")
    for name, r in results.items():
        action = f"{r['action_mse']:.4f}" if "action_mse" in r else "-"
        print(f"{name:<12}{r['action_mode']:<13}{r['psnr']:>10.2f}{r['ssim']:>8.3f}{action:>12}")
    print(f"wrote {out / 'comparison.json'} and {out / 'metrics_per_frame.png'}")
    return report


if __name__ == "__main__":
    main()
