"""bfloat16 autocast vs float32 for one ACVG training step on this machine's CPU (or GPU).

    python benchmarks/bench_precision.py [--image-size 64] [--batch-size 8] [--threads 2]

Prints the median step time of each and their ratio; `precision=auto` in the recipe picks bf16 only
where it is fast (CUDA, or CPUs with AMX). Results: benchmarks/results.md.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from acvg_rl.data.transforms import flow_maps
from acvg_rl.method.objective import ACVGObjective
from acvg_rl.method.phases import PHASES
from acvg_rl.world_model import build_world_model
from acvg_rl.training.setup import cpu_has_fast_bf16
from tensordict import TensorDict


def step_time(dtype: torch.dtype | None, args, repeats: int = 5) -> float:
    torch.manual_seed(0)
    wm = build_world_model("acvg", args.image_size, 2, widths=[16, 32, 64], convlstm_channels=64)
    objective = ACVGObjective(wm, PHASES["dual"], context_length=5)
    opt = torch.optim.Adam(wm.parameters(), 1e-4)
    frame = torch.rand(args.batch_size, 15, 3, args.image_size, args.image_size) * 2 - 1
    batch = TensorDict(frame=frame, flow=flow_maps(frame), action=torch.randn(args.batch_size, 15, 2),
                       batch_size=[args.batch_size, 15])
    times = []
    for i in range(repeats + 1):
        tic = time.perf_counter()
        with torch.autocast("cpu", dtype=dtype, enabled=dtype is not None):
            losses = objective(batch)
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        opt.zero_grad()
        total.backward()
        opt.step()
        if i:  # the first step warms up
            times.append(time.perf_counter() - tic)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    fp32 = step_time(None, args)
    bf16 = step_time(torch.bfloat16, args)
    print(f"CPU native bf16: {cpu_has_fast_bf16()}, threads {args.threads}, {args.image_size}x{args.image_size}, batch {args.batch_size}")
    print(f"float32 step {fp32 * 1e3:.0f} ms, bfloat16 autocast step {bf16 * 1e3:.0f} ms, "
          f"bf16/fp32 time ratio {bf16 / fp32:.2f}")


if __name__ == "__main__":
    main()
