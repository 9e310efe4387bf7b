"""The grouped-encoder lever on the training step: the cpu preset's step with the content and motion encoders
run as one grouped convolution per stage (the library since 2026-12-17) against running them one by one.

    python benchmarks/bench_grouped_encoders.py [--threads 1] [--repeats 8] [--write]

Both steps are `make_step` of bench_training_step.py (the trainer's step: rollout, losses with the
discriminator's, backward, Adam; batch 8, K=5, T=10, 64x64, bf16 autocast + channels_last where the CPU has
fast bf16, else fp32 + channels_last), built from the same seed; the only difference is
`Generator.grouped_encoders`. Timed interleaved in one process, medians after two warm-up steps each,
spread = max - min. (Their values agree within float rounding: tests/test_fast_paths.py.)
`--write` replaces the "Grouped encoders" section of benchmarks/results.md and writes results_grouped_encoders.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
import acvg_rl.models.generator as generator_module  # noqa: E402
from acvg_rl.training.setup import cpu_has_fast_bf16  # noqa: E402
from bench_training_step import make_step  # noqa: E402
from machine import machine_header  # noqa: E402
from results_page import write_section  # noqa: E402

SECTION = "## Grouped encoders (bench_grouped_encoders.py)"


def step_with(grouped: bool, phase: str, dtype):
    """The cpu preset's training step, with or without the grouped encoders."""
    groupable = generator_module.encoders_groupable
    if not grouped:
        generator_module.encoders_groupable = lambda encoders: False
    try:
        return make_step("cpu", 64, phase, dtype, True)
    finally:
        generator_module.encoders_groupable = groupable


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=8)
    p.add_argument("--phases", nargs="+", default=["generator", "dual"])
    p.add_argument("--write", action="store_true")
    p.add_argument("--results-dir", type=Path, default=HERE, help="where --write puts results.md and the JSON")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    dtype = torch.bfloat16 if cpu_has_fast_bf16() else None
    precision = "bf16+cl" if dtype is not None else "fp32+cl"
    rows = []
    for phase in args.phases:
        steps = {grouped: step_with(grouped, phase, dtype) for grouped in (True, False)}
        for step in steps.values():
            step()
            step()
        times = {grouped: [] for grouped in steps}
        for _ in range(args.repeats):
            for grouped, step in steps.items():
                tic = time.perf_counter()
                step()
                times[grouped].append(time.perf_counter() - tic)
        med = {g: statistics.median(ts) for g, ts in times.items()}
        row = dict(phase=phase, precision=precision, grouped_ms=1e3 * med[True], separate_ms=1e3 * med[False],
                   grouped_spread_ms=1e3 * (max(times[True]) - min(times[True])),
                   separate_spread_ms=1e3 * (max(times[False]) - min(times[False])), speedup=med[False] / med[True])
        rows.append(row)
        print(f"{phase}: grouped {row['grouped_ms']:.0f} ms, separate {row['separate_ms']:.0f} ms, "
              f"{row['speedup']:.3f}x", flush=True)
    header = machine_header(args.threads)
    lines = [SECTION, "", f"{header}. The cpu preset's training step (batch 8, K=5, T=10, 64x64, {precision}, "
             f"{args.threads} thread(s)) with the content and motion encoders as one grouped convolution per stage "
             f"against one by one; medians of {args.repeats} interleaved steps after warm-up, spread = max - min.", "",
             "| phase | grouped (ms) | spread | one by one (ms) | spread | speed-up |", "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| {r['phase']} | {r['grouped_ms']:.0f} | {r['grouped_spread_ms']:.0f} | {r['separate_ms']:.0f} | "
              f"{r['separate_spread_ms']:.0f} | {r['speedup']:.3f}x |" for r in rows]
    lines += ["", "Reproduce: `python benchmarks/bench_grouped_encoders.py --write`", ""]
    if args.write:
        write_section(args.results_dir / "results.md", "\n".join(lines))
        (args.results_dir / "results_grouped_encoders.json").write_text(json.dumps(dict(header=header, rows=rows), indent=1))
    else:
        print("\n".join(lines))
    return dict(rows=rows)


if __name__ == "__main__":
    main()
