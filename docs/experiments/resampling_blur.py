"""How much does warping each imagined frame again cost, by itself? No model: real test frames moved by a
known camera-like motion (a zoom toward the centre by 1/0.985 per step, the forward motion's look, and
optionally a sideways shift, a turn's), either warped once per step for 20 steps (what the warp decoder does to
its own predictions) or warped once by the composed motion, with the same interpolation.

    python docs/experiments/resampling_blur.py [DATASET_DIR]

Prints, per interpolation and motion, at t = 1, 4, ..., 19: the PSNR of the per-step result against the
one-resampling result (100 at t = 1: the same single warp), and the detail the per-step result keeps, its mean
absolute horizontal pixel difference over the one-resampling result's.
"""
import sys

import torch
import torch.nn.functional as F

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.metrics import psnr

torch.set_num_threads(1)
root = sys.argv[1] if len(sys.argv) > 1 else "datasets/ego_corridor_64px_20000f_s1"
frames = next(iter(iter_windows(root, "test", window=25, batch_size=16, max_windows=16)))["frame"][:, 4]
b, _, h, w = frames.shape
ys, xs = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
base = torch.stack([xs, ys], -1)[None]
zoom = 0.985  # each step samples p * zoom: the image grows by 1.5% a step


def sample(image, grid, mode):
    return F.grid_sample(image, grid.expand(b, -1, -1, -1), mode=mode, padding_mode="border",
                         align_corners=True).clamp(-1, 1)


for shift in (0.0, 0.013):  # normalized units: 0.013 = 0.4 pixel a step at 64 pixels
    for mode in ("bilinear", "bicubic"):
        x, row, kept = frames, [], []
        for t in range(1, 21):
            x = sample(x, base * zoom + torch.tensor([shift, 0.0]), mode)
            total = base * zoom ** t + torch.tensor([shift * sum(zoom ** i for i in range(t)), 0.0])
            once = sample(frames, total, mode)
            row.append(psnr(x, once).mean().item())
            kept.append(((x[..., 1:] - x[..., :-1]).abs().mean() / (once[..., 1:] - once[..., :-1]).abs().mean()).item())
        print(f"shift {shift:.3f} {mode:8s} t=1,4,..,19: PSNR", " ".join(f"{v:.1f}" for v in row[::3]),
              "| detail kept", " ".join(f"{v:.2f}" for v in kept[::3]))
