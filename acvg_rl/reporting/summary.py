"""The one-screen summary printed at the end of a training run."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def format_summary(report: dict[str, Any], run_dir: Path, history: list[dict[str, float]]) -> str:
    """Where things are, the last losses of each phase, and the held-out metrics against the references."""
    lines = ["", "=" * 72, f"ACVG run: {report['model']}  ({run_dir})", "-" * 72]
    last = {}
    for row in history:
        last[row["phase"]] = row
    for phase, row in last.items():
        terms = ", ".join(f"{k.replace('loss_', '')} {v:.4f}" for k, v in row.items()
                          if k.startswith("loss_") and k not in ("loss_d_real", "loss_d_fake"))
        lines.append(f"phase {phase:<9} step {row['step']:>6}: {terms}")
    lines.append("-" * 72)
    lines.append(f"held-out {report['split']} split, K={report['context']} -> T={report['horizon']} "
                 f"(mean over predicted frames):")
    lines.append(f"  {'model':<12}{'PSNR (dB)':>10}{'SSIM':>8}{'action MSE':>12}{'windows':>9}")
    results = report["results"]
    for name, r in results.items():
        action = f"{r['action_mse']:.4f}" if "action_mse" in r else "-"
        lines.append(f"  {name:<12}{r['psnr']:>10.2f}{r['ssim']:>8.3f}{action:>12}{r['num_windows']:>9}")
    model, ref = results.get(report["model"]), results.get("copy_last")
    if model and ref:
        better = model["psnr"] > ref["psnr"] and model["ssim"] > ref["ssim"]
        lines.append(f"  vs copy_last: PSNR {model['psnr'] - ref['psnr']:+.2f} dB, SSIM {model['ssim'] - ref['ssim']:+.3f}"
                     f"  -> {'beats' if better else 'does NOT beat'} the copy-last-frame reference")
    for name, r in results.items():
        if "held_action_mse" in r:
            lines.append(f"  {name} actions: MSE {r['action_mse']:.4f} vs {r['held_action_mse']:.4f} holding a_(K-1)")
    lines.append("-" * 72)
    lines.append(f"config {run_dir / 'config.yaml'} | checkpoints {run_dir / 'checkpoints'} | model {run_dir / 'model.pt'}")
    lines.append(f"metrics {run_dir / 'eval.json'} | logs {run_dir / 'logs'} | figures {run_dir / 'metrics_per_frame.png'}, "
                 f"{run_dir / 'example.png'}")
    lines.append(f"recording: rerun {run_dir / 'run.rrd'}")
    lines.append("=" * 72)
    return "\n".join(lines)
