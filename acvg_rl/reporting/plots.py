"""Figures a paper would show: metrics per predicted frame, and predicted vs true clips and actions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from acvg_rl.data.transforms import float_to_frames  # noqa: E402


def plot_metrics_per_frame(results: dict[str, dict[str, Any]], path: str | Path) -> Path:
    """PSNR and SSIM against the predicted frame index, one line per model (the paper's Fig. 3 layout)."""
    keys = [k for k in ("psnr", "ssim") if all(f"{k}_per_step" in r for r in results.values())]
    has_action = any("action_mse_per_step" in r for r in results.values())
    fig, axes = plt.subplots(1, len(keys) + has_action, figsize=(4.2 * (len(keys) + has_action), 3.4))
    for ax, key in zip(axes, keys):
        for name, r in results.items():
            steps = range(1, len(r[f"{key}_per_step"]) + 1)
            ax.plot(steps, r[f"{key}_per_step"], marker=".", label=name)
        ax.set_xlabel("predicted frame")
        ax.set_ylabel(key.upper() + (" (dB)" if key == "psnr" else ""))
        ax.grid(alpha=0.3)
    if has_action:
        ax = axes[-1]
        for name, r in results.items():
            if "action_mse_per_step" in r:
                steps = range(1, len(r["action_mse_per_step"]) + 1)
                ax.plot(steps, r["action_mse_per_step"], marker=".", label=f"{name} actor")
                ax.plot(steps, r["held_action_mse_per_step"], ls="--", color="gray", label="held a_(K-1)")
                ax.legend(fontsize=8)
        ax.set_xlabel("predicted frame")
        ax.set_ylabel("action squared error (normalized)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_example(example: dict[str, torch.Tensor], model_names: list[str], path: str | Path, max_frames: int = 10) -> Path:
    """A grid: the true future on top, each model's prediction below, every other frame up to `max_frames`."""
    truth = example["truth"]
    steps = list(range(0, truth.shape[0], max(1, truth.shape[0] // max_frames)))[:max_frames]
    rows = [("truth", truth)] + [(n, example[n]) for n in model_names if n in example]
    fig, axes = plt.subplots(len(rows), len(steps), figsize=(1.2 * len(steps), 1.25 * len(rows)), squeeze=False)
    for r, (name, frames) in enumerate(rows):
        for c, t in enumerate(steps):
            ax = axes[r][c]
            ax.imshow(float_to_frames(frames[t]).permute(1, 2, 0).numpy())
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(name, fontsize=7)
            if r == 0:
                ax.set_title(f"t+{t + 1}", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
