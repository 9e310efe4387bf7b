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

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.metrics import psnr
from acvg_rl.models.blocks import warp  # the warp decoder's own sampling (border padding)

torch.set_num_threads(1)
root = sys.argv[1] if len(sys.argv) > 1 else "datasets/ego_corridor_64px_20000f_s1"
frames = next(iter(iter_windows(root, "test", window=25, batch_size=16, max_windows=16)))["frame"][:, 4]
b, _, h, w = frames.shape
ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
centre = torch.stack([xs - (w - 1) / 2, ys - (h - 1) / 2])[None]  # [1, 2, H, W] pixels from the centre
zoom = 0.985  # each step samples p * zoom about the centre: the image grows by 1.5% a step


def moved(image, scale, shift, mode):
    """image sampled at centre + scale * (p - centre) + (shift, 0) pixels: `warp` with that displacement."""
    displacement = (centre * (scale - 1)).expand(b, -1, -1, -1).clone()
    displacement[:, 0] += shift
    return warp(image, displacement, mode).clamp(-1, 1)


for shift in (0.0, 0.4):  # pixels a step: 0.4 is a turn's sideways image motion at 64 pixels
    for mode in ("bilinear", "bicubic"):
        x, row, kept = frames, [], []
        for t in range(1, 21):
            x = moved(x, zoom, shift, mode)
            once = moved(frames, zoom ** t, shift * sum(zoom ** i for i in range(t)), mode)
            row.append(psnr(x, once).mean().item())
            kept.append(((x[..., 1:] - x[..., :-1]).abs().mean() / (once[..., 1:] - once[..., :-1]).abs().mean()).item())
        print(f"shift {shift:.1f} px {mode:8s} t=1,4,..,19: PSNR", " ".join(f"{v:.1f}" for v in row[::3]),
              "| detail kept", " ".join(f"{v:.2f}" for v in kept[::3]))
