"""Planning speed: one MPC decision of `recipes/control.py` with the imagination in fp32 against bf16 autocast.

    python benchmarks/bench_planning.py [--threads 1] [--decisions 40] [--planner cem] [--write]

One `MPCController` decision (warm the model up on the last K real frames, then torchrl's CEM or MPPI
planner inside the `ImaginationEnv`) with `configs/control.yaml`'s planner settings (K=5, horizon 3,
8 candidates, top 3, 2 optimisation steps) and the cpu-preset ACVG of `bench_imagination.py` (64x64). Two
controllers on the same model and the same observations, one with `autocast_dtype=None` (the recipe's
`precision=fp32`, its default) and one with torch.bfloat16 (`precision=bf16`; `auto` picks it on CPUs with
AVX512-BF16 or AMX), timed interleaved, decision by decision; medians after warm-up, spread 10th-90th
percentile. `--write` replaces the "Planning" section of benchmarks/results.md and writes
results_planning.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from acvg_rl.control.mpc import MPCController  # noqa: E402
from acvg_rl.training.setup import cpu_has_fast_bf16  # noqa: E402
from bench_imagination import make_model  # noqa: E402
from machine import machine_header  # noqa: E402
from results_page import write_section  # noqa: E402

SECTION = "## Planning (bench_planning.py)"
CONTROL = OmegaConf.load(HERE.parent / "configs" / "control.yaml")
#: EgoCorridorGoal's action range (forward speed m/s, turn rate rad/s): Turtlebot3 Burger's
ACTION_HIGH = [0.22, 2.84]


def observations(n: int, size: int = 64) -> list[TensorDict]:
    g = torch.Generator().manual_seed(0)
    return [TensorDict(frame=torch.randint(0, 256, (size, size, 3), dtype=torch.uint8, generator=g),
                       goal=torch.randint(0, 256, (size, size, 3), dtype=torch.uint8, generator=g))
            for _ in range(n)]


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1, help="the control recipe's default num_threads is 1")
    p.add_argument("--decisions", type=int, default=40)
    p.add_argument("--warmup", type=int, default=6)
    p.add_argument("--planner", default="cem", choices=["cem", "mppi"])
    p.add_argument("--results-dir", type=Path, default=HERE)
    p.add_argument("--write", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    wm = make_model(True)
    high = np.asarray(ACTION_HIGH, dtype=np.float32)
    mpc = OmegaConf.to_container(CONTROL.mpc)
    controllers = {name: MPCController(wm, args.planner, -high, high, high, autocast_dtype=dtype, **mpc)
                   for name, dtype in (("fp32", None), ("bf16", torch.bfloat16))}
    times: dict[str, list[float]] = {name: [] for name in controllers}
    for c in controllers.values():
        c.reset(0, None)
    for i, obs in enumerate(observations(args.warmup + args.decisions)):
        for name, c in controllers.items():
            tic = time.perf_counter()
            c(obs)
            if i >= args.warmup:
                times[name].append(time.perf_counter() - tic)
    rows = {name: {"median_ms": 1e3 * statistics.median(ts), "p10_ms": 1e3 * float(np.percentile(ts, 10)),
                   "p90_ms": 1e3 * float(np.percentile(ts, 90))} for name, ts in times.items()}
    speedup = rows["fp32"]["median_ms"] / rows["bf16"]["median_ms"]
    header = machine_header(args.threads)
    lines = [SECTION, "",
             f"{header}; fast bf16 on this CPU: {cpu_has_fast_bf16()}. One MPC decision of `recipes/control.py` "
             f"({args.planner}, K={mpc['context']}, horizon {mpc['horizon']}, {mpc['candidates']} candidates, top "
             f"{mpc['top_k']}, {mpc['optim_steps']} optimisation steps), the cpu-preset ACVG at 64x64; the two "
             f"controllers interleaved over the same {args.decisions} observations after {args.warmup} warm-up; "
             "spread 10th-90th percentile.", "",
             "| imagination | median ms / decision | p10 | p90 |", "|---|---:|---:|---:|"]
    labels = {"fp32": "fp32 (`precision=fp32`, the default)", "bf16": "bf16 autocast (`precision=bf16`)"}
    lines += [f"| {labels[n]} | {r['median_ms']:.1f} | {r['p10_ms']:.1f} | {r['p90_ms']:.1f} |" for n, r in rows.items()]
    lines += ["", f"**bf16 autocast: {speedup:.2f}x faster decisions** (fp32 median / bf16 median).", "",
              "Reproduce: `python benchmarks/bench_planning.py --write`", ""]
    text = "\n".join(lines)
    print(text)
    result = {"header": header, "threads": args.threads, "planner": args.planner, "mpc": mpc, "rows": rows,
              "speedup": speedup}
    if args.write:
        write_section(args.results_dir / "results.md", text)
        (args.results_dir / "results_planning.json").write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
