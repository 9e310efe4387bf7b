"""A model-free reference for EgoCorridor: the last observed frame turned by the camera's yaw alone.

    python docs/experiments/rotation_reference.py DATASET_DIR [FOV_DEG]

On the same held-out windows as `score.py` (the first 96 test windows, K=5, T=20), predicts x_(K-1+s) as
x_(K-1) seen by a pinhole camera (horizontal FOV_DEG=80, EgoCorridor's default) turned by the summed turn
rates of the true future actions (or of the held a_(K-1)) times the dataset's time step: the exact image of a
pure rotation about the camera's vertical axis, border pixels where the view was not seen, no forward motion,
no learning. Prints the mean PSNR over the 20 frames and per frame for the true and the held turn rates and
for copy-last. How much of what a trained model gets from its actions does the rotation alone explain?
(docs/experiments.md, "Ninth round").
"""

import json
import math
import sys

import torch
import torch.nn.functional as F

from acvg_rl.data.dataset import iter_windows, read_metadata
from acvg_rl.evaluation.metrics import psnr

K, T = 5, 20


def rotate(image: torch.Tensor, yaw: torch.Tensor, focal: float) -> torch.Tensor:
    """image [B, C, H, W] as seen after turning left by yaw [B] radians (backward warp, bilinear)."""
    _, _, h, w = image.shape
    cols = torch.arange(w) + 0.5 - w / 2
    rows = torch.arange(h) + 0.5 - h / 2
    phi = torch.atan(-cols / focal)[None, :]  # each column's angle, left positive
    src = (phi + yaw[:, None]).clamp(-1.5, 1.5)  # the direction it looked along before the turn
    src_col = w / 2 - focal * torch.tan(src)  # continuous column (pixel edges at integers)
    src_row = rows[None, :, None] * (torch.cos(phi) / torch.cos(src))[:, None, :] + h / 2
    grid = torch.stack([(src_col[:, None, :].expand(-1, h, -1)) / w * 2 - 1, src_row / h * 2 - 1], dim=-1)
    return F.grid_sample(image, grid, mode="bilinear", padding_mode="border", align_corners=False)


def main(root: str, fov_deg: float = 80.0, num_windows: int = 96) -> dict:
    meta = read_metadata(root)
    dt, w_scale = float(meta["time_step"]), float(meta["action_normalizers"][1])
    width = meta["image_size"][1]
    focal = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    sums = {"true": torch.zeros(T), "held": torch.zeros(T), "copy_last": torch.zeros(T)}
    n = 0
    for batch in iter_windows(root, "test", window=K + T, batch_size=16, max_windows=num_windows):
        frames, actions = batch["frame"], batch["action"]
        last = frames[:, K - 1]
        turns = {"true": actions[:, K - 1:K - 1 + T, 1], "held": actions[:, K - 1:K, 1].expand(-1, T)}
        for name, turn in turns.items():
            yaw = (turn * w_scale * dt).cumsum(1)  # heading change after each step
            for s in range(T):
                sums[name][s] += psnr(rotate(last, yaw[:, s], focal), frames[:, K + s]).sum()
        for s in range(T):
            sums["copy_last"][s] += psnr(last, frames[:, K + s]).sum()
        n += len(frames)
    return {name: {"psnr": (v / n).mean().item(), "psnr_per_step": (v / n).tolist()} for name, v in sums.items()}


if __name__ == "__main__":
    torch.set_num_threads(1)
    print(json.dumps(main(sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else 80.0)))
