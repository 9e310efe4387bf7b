"""Our training step against the official ACVG code's (TF2 / Keras 2), run one after the other on this machine.

    python benchmarks/bench_official.py [--phases generator dual] [--sizes 64] [--steps 10] [--threads 2] [--write]

The official side is `official_step.py` of ../shared/official-baseline (its README says how to prepare the TF
venv: `GIT_DIR=<bare clone> INSTALL=1 bash prepare.sh`; its src/utils.py also imports cv2, so add
`~/.cache/acvg-official/tfvenv/bin/pip install opencv-python-headless`): the repository's own `Train.train_step` under
`tf.function`, official widths 32/64/128, ConvLSTM 128, batch 8, K=5, T=10. Ours is the same configuration
(`build_world_model("acvg", size, 2)` defaults = the official architecture) through the step of
`bench_training_step.py` in fp32 NCHW, fp32 channels_last and bf16 autocast + channels_last. Every variant runs
in a fresh process, so its peak RSS is its own; each is timed as a median over `--steps` steps after warm-up,
at the same thread count, alternating official and ours per phase so drift hits both. Ratios are official
seconds / ours. `--write` replaces the "Against the official code" section of benchmarks/results.md and writes
results_official.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SECTION = "## Against the official code (bench_official.py)"
OURS = {"fp32": ("fp32", False), "fp32+cl": ("fp32", True), "bf16+cl": ("bf16", True)}


def official(args: argparse.Namespace, phase: str, size: int) -> dict:
    script = Path(args.official_dir) / "official_step.py"
    python = Path(args.tf_python).expanduser()
    if not script.exists() or not python.exists():
        raise SystemExit(f"error: the official code is not prepared: need {script} and {python} "
                         f"(see {Path(args.official_dir) / 'README.md'})")
    env = {**os.environ, "TF_USE_LEGACY_KERAS": "1", "TF_CPP_MIN_LOG_LEVEL": "2"}
    out = subprocess.run([str(python), str(script), "--phase", phase, "--image-size", str(size), "--warmup", "3",
                          "--steps", str(args.steps), "--threads", str(args.threads)],
                         check=True, capture_output=True, text=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def ours(args: argparse.Namespace, phase: str, size: int, variant: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--_ours", phase, str(size), variant, "--steps", str(args.steps),
                          "--threads", str(args.threads)], check=True, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _run_ours(phase: str, size: int, variant: str, steps: int, threads: int) -> None:
    """(in a fresh process) time our step of `variant` and print one JSON line."""
    import torch

    sys.path.insert(0, str(HERE))
    from bench_training_step import make_step

    torch.set_num_threads(threads)
    precision, channels_last = OURS[variant]
    step = make_step("official", size, phase, torch.bfloat16 if precision == "bf16" else None, channels_last)
    for _ in range(3):
        step()
    times = []
    for _ in range(steps):
        tic = time.perf_counter()
        step()
        times.append(time.perf_counter() - tic)
    print(json.dumps({"median_step_s": statistics.median(times), "min_step_s": min(times),
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", nargs="+", default=["generator", "dual"], choices=["generator", "actor", "dual"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[64])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--official-dir", default=str(ROOT.parent / "shared" / "official-baseline"))
    parser.add_argument("--tf-python", default="~/.cache/acvg-official/tfvenv/bin/python")
    parser.add_argument("--write", action="store_true")
    parser.add_argument("--results-dir", default=str(HERE))
    parser.add_argument("--_ours", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._ours:
        phase, size, variant = args._ours
        _run_ours(phase, int(size), variant, args.steps, args.threads)
        return
    sys.path.insert(0, str(HERE))
    from machine import machine_header, machine_info
    from results_page import write_section

    rows = []
    for size in args.sizes:
        for phase in args.phases:
            ref = official(args, phase, size)
            print(f"official {size} {phase}: {ref['median_step_s']:.3f} s, {ref['peak_rss_mb']:.0f} MB", flush=True)
            for variant in OURS:
                got = ours(args, phase, size, variant)
                rows.append({"size": size, "phase": phase, "variant": variant, "official_s": ref["median_step_s"],
                             "official_rss_mb": ref["peak_rss_mb"], "ours_s": got["median_step_s"],
                             "ours_rss_mb": got["peak_rss_mb"], "speedup": ref["median_step_s"] / got["median_step_s"],
                             "rss_ratio": got["peak_rss_mb"] / ref["peak_rss_mb"], "tf": ref.get("tf")})
                print(f"  ours {variant}: {got['median_step_s']:.3f} s, {got['peak_rss_mb']:.0f} MB, "
                      f"x{rows[-1]['speedup']:.2f}", flush=True)
    lines = [SECTION, "",
             f"{machine_header(args.threads)}; TF {rows[0]['tf'] if rows else '?'}. Official widths 32/64/128, ConvLSTM "
             f"128, batch 8, K=5, T=10; each variant in its own process, median of {args.steps} steps after 3 "
             "warm-up; speed-up = official seconds / ours; RSS = the process's peak.", "",
             "| size | phase | ours | official s / step | ours s / step | speed-up | official peak RSS (MB) | ours peak RSS (MB) | RSS ours / official |",
             "|---:|---|---|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {r['size']} | {r['phase']} | {r['variant']} | {r['official_s']:.3f} | {r['ours_s']:.3f} | "
              f"{r['speedup']:.2f}x | {r['official_rss_mb']:.0f} | {r['ours_rss_mb']:.0f} | {r['rss_ratio']:.2f} |"
              for r in rows]
    lines += ["", "Reproduce: `python benchmarks/bench_official.py --write` (after preparing the official code, "
              "../shared/official-baseline/README.md)", ""]
    print("\n".join(lines))
    if args.write:
        out = Path(args.results_dir)
        write_section(out / "results.md", "\n".join(lines))
        (out / "results_official.json").write_text(json.dumps({"machine": machine_info(args.threads), "rows": rows},
                                                             indent=1))


if __name__ == "__main__":
    main()
