"""How fast the embedded world renders and records: frames/s and the seconds to build the default dataset.

    python benchmarks/bench_render.py            # full: the default 20,000 + 4,000 frame dataset at 64x64
    python benchmarks/bench_render.py --quick    # a smaller dataset, no results.md update

Single process, one thread. Writes its section of benchmarks/results.md (unless --quick or --no-write).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import date
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from acvg_rl.data.recorder import record_default_dataset  # noqa: E402
from acvg_rl.envs import EgoCorridorEnv, ScriptedController  # noqa: E402
from results_page import write_section  # noqa: E402

SECTION = "## Rendering (bench_render.py)"
RESULTS = Path(__file__).with_name("results.md")


def _render_fps(size: int, frames: int) -> float:
    """Camera frames/s alone: `Renderer.render` at the poses of a controller run (pedestrians included)."""
    env = EgoCorridorEnv(image_size=size)
    controller = ScriptedController(env, seed=0)
    obs, info = env.reset(seed=0)
    states = []
    for _ in range(frames):
        obs, _, _, _, info = env.step(controller(obs, info))
        states.append((env.pose.copy(), env.crowd.sprites()))
    start = time.perf_counter()
    for pose, sprites in states:
        env.renderer.render(env.plan, *pose, sprites)
    return frames / (time.perf_counter() - start)


def _dataset(train: int, test: int, size: int) -> tuple[float, int]:
    """Seconds to build the default dataset (render + physics + pedestrians + controller), and its frames."""
    start = time.perf_counter()
    frames = sum(len(e) for e in record_default_dataset(num_train_frames=train, num_test_frames=test,
                                                        image_size=size, seed=0))
    return time.perf_counter() - start, frames


def _write(lines: list[str], results: Path = RESULTS) -> None:
    write_section(results, SECTION + "\n\n" + "\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2,000 + 400 frames; does not write results.md")
    parser.add_argument("--no-write", action="store_true", help="print only")
    parser.add_argument("--write", action="store_true", help="write results.md even with --quick")
    parser.add_argument("--results-dir", type=Path, default=RESULTS.parent, help="where results.md and the JSON go")
    args = parser.parse_args()
    train, test = (2000, 400) if args.quick else (20000, 4000)

    render = {size: _render_fps(size, 300 if size < 256 else 100) for size in (64, 128, 256)}
    for size, fps in render.items():
        print(f"render only {size}x{size}: {fps:,.0f} frames/s")
    seconds, frames = _dataset(train, test, 64)
    print(f"default dataset ({train:,} train + {test:,} test frames, 64x64, render + controller): "
          f"{seconds:.1f} s, {frames / seconds:,.0f} frames/s")
    if args.no_write or (args.quick and not args.write):
        return
    cpu = platform.processor() or platform.machine()
    args.results_dir.mkdir(parents=True, exist_ok=True)
    _write([
        "Building the synthetic default dataset: `record_default_dataset()` (EgoCorridor, 500-frame episodes, a "
        "fresh floor plan each, 3 pedestrians, the scripted controller), single process, one thread.",
        "",
        "| what | frames/s | total |",
        "|---|---|---|",
        f"| default dataset, {train:,} train + {test:,} test frames at 64x64 (render + physics + controller) "
        f"| {frames / seconds:,.0f} | **{seconds:.1f} s** |",
        *(f"| camera render only, {s}x{s} | {fps:,.0f} | |" for s, fps in render.items()),
        "",
        f"Measured {date.today().isoformat()}{' (--quick: a smaller dataset)' if args.quick else ''}, {cpu}, {os.cpu_count()} logical CPUs shared with other jobs, "
        f"Python {platform.python_version()}, NumPy {np.__version__}.",
        "",
        "Reproduce:",
        "",
        "```",
        "python benchmarks/bench_render.py",
        "```",
    ], args.results_dir / "results.md")
    (args.results_dir / "results_render.json").write_text(json.dumps(
        {"quick": args.quick, "train_frames": train, "test_frames": test, "dataset_s": seconds,
         "dataset_frames_per_s": frames / seconds, "render_frames_per_s": render}, indent=1))
    print(f"wrote the section {SECTION!r} of {args.results_dir / 'results.md'} and results_render.json")


if __name__ == "__main__":
    main()
