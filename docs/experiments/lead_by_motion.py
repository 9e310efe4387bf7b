"""Where the closed loop leads copy-last: the held-out windows in quartiles of how much the true frames change.

    python docs/experiments/lead_by_motion.py RUN_DIR [NUM_WINDOWS]

Rolls the run's model out in closed loop on the first NUM_WINDOWS=96 test windows (K=5, T=20, two threads,
float32) and prints, for each quartile of the true change |x_(K+20) - x_K| (mean absolute, frames in [-1, 1]),
the mean |turn rate| of its future actions, the PSNR of the model and of copy-last over the 20 frames and at
t=20, and in how many windows the model is below copy-last.
"""

import sys

import torch

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr
from acvg_rl.world_model import build_world_model
from score import run_dataset  # docs/experiments/score.py, beside this script

torch.set_num_threads(2)
torch.set_flush_denormal(True)
K, T = 5, 20


def main(run: str, num_windows: int = 96) -> None:
    model, record = load_run_model(run)
    copy = build_world_model("copy_last", record["image_size"], record["action_dim"])  # the evaluation's reference
    rows = []  # (true change, |w|, model PSNR, copy-last PSNR, model PSNR at t=20, copy-last PSNR at t=20)
    with torch.no_grad():
        for w in iter_windows(run_dataset(run), "test", window=K + T, batch_size=16, max_windows=num_windows):
            ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
            pred = model.rollout(ctx, T, "closed_loop")["frame"]
            last = copy.rollout(ctx, T, "fixed")["frame"]
            p_model, p_last = psnr(pred, fut["frame"]), psnr(last, fut["frame"])  # [B, T]
            change = (fut["frame"][:, -1] - w[:, K - 1]["frame"]).abs().flatten(1).mean(1)
            turn = fut["action"][..., 1].abs().mean(1)
            rows += zip(change.tolist(), turn.tolist(), p_model.mean(1).tolist(), p_last.mean(1).tolist(),
                        p_model[:, -1].tolist(), p_last[:, -1].tolist())
    rows.sort()
    n = len(rows)
    print(f"{n} windows; the model below copy-last over the 20 frames in {sum(r[2] < r[3] for r in rows)}, "
          f"at t=20 in {sum(r[4] < r[5] for r in rows)}")
    print("| quartile of the true change | change | mean abs turn rate | model (dB) | copy-last | lead | lead at t=20 | below copy-last at t=20 |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for q in range(4):
        part = rows[q * n // 4:(q + 1) * n // 4]
        mean = [sum(r[j] for r in part) / len(part) for j in range(6)]
        below = sum(r[4] < r[5] for r in part)
        print(f"| {q + 1} | {mean[0]:.3f} | {mean[1]:.3f} | {mean[2]:.2f} | {mean[3]:.2f} | {mean[2] - mean[3]:+.2f} | "
              f"{mean[4] - mean[5]:+.2f} | {below} of {len(part)} |")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 96)
