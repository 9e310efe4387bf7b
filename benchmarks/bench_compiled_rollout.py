"""Batch-1 imagination with the whole closed-loop rollout under one torch.compile, against per-step compile.

    python benchmarks/bench_compiled_rollout.py [--threads 2] [--repeats 25]

The cpu-preset ACVG of `bench_imagination.py` (64x64, K=5 context frames, T=20 predicted, batch 1,
`torch.inference_mode`, channels_last), rolled out in closed loop four ways, interleaved, medians over
`--repeats`: the library's eager `rollout`; `bench_imagination.compiled` (the generator's and the actor's
forwards compiled one by one, inductor with freezing) in fp32 and under bf16 autocast; and one compiled
function holding the whole rollout (the K-1 context steps and the 20 predicted steps unrolled into one graph,
`bench_world_model_step.plain_rollout_tensors`: plain tensor calls of `generator.observe/step` and
`actor.observe/step`), in fp32 and bf16. Prints the
compile times, the largest difference of the predicted frames from the eager rollout, and the times.
Compiling the whole rollout takes minutes (about 4 per precision on 2 cores); the weights are frozen in,
so it serves a planner that runs many rollouts of fixed weights. Not a library path: nothing in
`acvg_rl` depends on torch.compile.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from bench_imagination import T, autocast, compiled, make_context, make_model, sample_paths  # noqa: E402
from bench_world_model_step import plain_rollout_tensors  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=25)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    import torch._inductor.config as inductor_config
    inductor_config.freezing = True
    wm = make_model(True).eval()
    ctx = make_context(1)
    tensors = (ctx["frame"], ctx["flow"], ctx["action"])
    per_step = compiled(wm)
    with torch.inference_mode():
        ref = wm.rollout(ctx, T)["frame"]
        paths = {"eager": lambda: wm.rollout(ctx, T)["frame"]}
        for name, dtype in (("fp32", None), ("bf16", torch.bfloat16)):
            def step_path(dtype=dtype):
                with autocast(dtype):
                    return per_step.rollout(ctx, T)["frame"]
            whole = torch.compile(functools.partial(plain_rollout_tensors, wm, horizon=T), dynamic=False)

            def whole_path(whole=whole, dtype=dtype):
                with autocast(dtype):
                    return whole(*tensors)
            for label, fn in ((f"per-step compiled, {name}", step_path), (f"whole rollout compiled, {name}", whole_path)):
                tic = time.perf_counter()
                fn()
                print(f"compile {label}: {time.perf_counter() - tic:.0f} s", flush=True)
                paths[label] = fn
        diffs = {n: (fn().float() - ref).abs().max().item() for n, fn in paths.items()}
        times = sample_paths(paths, args.repeats, warmup=3)
    eager = statistics.median(times["eager"])
    out = {}
    for n, ts in times.items():
        med = statistics.median(ts)
        out[n] = {"median_ms": 1e3 * med, "min_ms": 1e3 * min(ts), "speedup": eager / med, "max_diff": diffs[n]}
        print(f"{n:32s} {1e3 * med:6.1f} ms (min {1e3 * min(ts):5.1f})  x{eager / med:.2f}  max|diff| {diffs[n]:.1e}")
    return out


if __name__ == "__main__":
    main()
