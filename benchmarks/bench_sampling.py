"""The data path: what the trainer samples, against PNG decoding, as a share of a training step, and as the
dataset grows.

Builds synthetic datasets with ``build_dataset`` (episodes of a camera panning over a smooth random texture
plus sensor noise, so the PNGs compress like camera images rather than noise) in a temporary folder and
measures, in one process, interleaved, medians over repeats (spread: 10th-90th percentile):

(a) what ``recipes/train_acvg.py`` runs: ``sample_windows`` of a ``make_replay_buffer(..., model_inputs=False)``
    buffer (``WindowSampler`` index draw + ``MemmapRowStorage`` index_select gather, uint8 frames), then
    ``WindowToModelInputs`` (uint8 -> float in [-1, 1] + flow maps) on the training device (here the CPU),
    each alone and together;
(b) decoding the same windows from one PNG file per frame (``cv2.imread`` + BGR->RGB + stack), uint8 alone
    and with the same float + flow conversion; checked to give the very same frames;
(c) the sample (+ conversion) as a share of one cpu-preset training step in the same process
    (``make_step`` of bench_training_step.py, generator phase, batch 8, K=5, T=10, bf16 autocast +
    channels_last where the CPU has fast bf16, else fp32 + channels_last: what precision=auto runs);
(d) the sample time and the process memory (VmRSS, RssAnon, RssFile from /proc/self/status) as the dataset
    grows (default 10,000 and 100,000 frames at 32x32, each in a fresh process).

Both (a) and (b) read warm files (the page cache holds the PNGs and the memory map alike): this compares
decoding, not the disk.

    python benchmarks/bench_sampling.py --write          # prints the result, updates benchmarks/results.md
    python benchmarks/bench_sampling.py --quick          # small sizes and few repeats: a smoke run
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch
from torchrl.data import ReplayBuffer, SliceSampler, TensorDictReplayBuffer

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from acvg_rl.data.dataset import BuildOptions, build_dataset, load_storage, make_replay_buffer, sample_windows  # noqa: E402
from acvg_rl.data.episode import Episode  # noqa: E402
from acvg_rl.data.transforms import WindowToModelInputs, flow_maps, frames_to_float  # noqa: E402
from machine import machine_header, proc_status_kib  # noqa: E402
from results_page import write_section  # noqa: E402

RESULTS = HERE / "results.md"
SECTION = "## Sampling (bench_sampling.py)"
ROWS = (
    ("sample_u8", "(a) trainer: `sample_windows` of a `model_inputs=False` buffer (index draw + index_select, uint8)"),
    ("convert", "(a) trainer: `WindowToModelInputs` alone (uint8 -> float + flow maps)"),
    ("trainer", "(a) trainer: both, `to_model_inputs(sample_windows(buffer))`"),
    ("buffer_float", "(a) the same inside the buffer (`model_inputs=True`, the transform in the buffer)"),
    ("gather", "(a) breakdown: `storage.get(index)` of the same rows (uint8 index_select only)"),
    ("draw", "(a) breakdown: `WindowSampler.sample` alone (the index draw)"),
    ("below_buffer", "(a) breakdown: the draw + the gather without the replay buffer's `sample` layer "
                     "(`storage.get(sampler.sample(...)[0])`, reshaped to [B, L])"),
    ("plain_buffer", "(a) breakdown: torchrl's plain `ReplayBuffer` over the same storage and sampler (no "
                     "\"index\" in the batch: `sample(return_info=True)` gives it apart)"),
    ("slice_u8", "(a) baseline: the same buffer with torchrl's `SliceSampler` (the trainer's sampler before "
                 "2026-12-18; the same windows)"),
    ("png_u8", "(b) PNG: `cv2.imread` + BGR->RGB + stack, uint8"),
    ("png_float", "(b) PNG: the same + uint8 -> float + flow maps"),
)


def synthetic_episodes(num_frames: int, num_episodes: int, size: int, seed: int):
    """A camera panning (speed set by the action) over a smooth random texture, plus mild sensor noise."""
    rng = np.random.default_rng(seed)
    length = num_frames // num_episodes
    for i in range(num_episodes):
        coarse = rng.integers(0, 256, (size // 8, size, 3), dtype=np.uint8)
        texture = cv2.resize(coarse, (size * 8, size), interpolation=cv2.INTER_CUBIC)
        actions = np.clip(np.cumsum(rng.normal(0, 0.2, (length, 2)), 0), -1, 1).astype(np.float32)
        pos = np.cumsum(2 + np.round(2 * actions[:, 0])).astype(int) % (size * 7)
        frames = np.stack([texture[:, p:p + size] for p in pos]).astype(np.int16)
        frames += rng.integers(-3, 4, frames.shape, dtype=np.int16)
        yield Episode(np.clip(frames, 0, 255).astype(np.uint8), actions, "synthetic", f"pan{i}",
                      "train" if i < num_episodes - max(1, num_episodes // 10) else "test")


def build(work: Path, frames: int, size: int, window: int, seed: int) -> tuple[Path, float]:
    """A synthetic dataset of `frames` frames (500-frame episodes, 10% test); (its folder, build seconds)."""
    tic = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        root = build_dataset(synthetic_episodes(frames, max(2, frames // 500), size, seed), work / f"ds{frames}_{size}",
                             BuildOptions(image_size=size, train_window=window), progress=False)
    return root, time.perf_counter() - tic


def write_pngs(root: Path, png_dir: Path) -> list[str]:
    """Every train frame as png_dir/<storage row>.png; returns the paths by storage row."""
    frames = load_storage(root, "train").get(slice(None))["frame"].permute(0, 2, 3, 1).numpy()
    png_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, frame in enumerate(frames):
        path = str(png_dir / f"{i:06d}.png")
        if not cv2.imwrite(path, cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)):
            raise OSError(f"cannot write {path}")
        paths.append(path)
    return paths


def decode_windows_u8(paths: list[str], index: np.ndarray) -> torch.Tensor:
    """[B, L] storage rows -> uint8 [B, L, 3, H, W] frames decoded from the PNG files."""
    images = [cv2.cvtColor(cv2.imread(paths[i], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) for i in index.reshape(-1)]
    stacked = np.stack(images).reshape(*index.shape, *images[0].shape)
    return torch.from_numpy(stacked).permute(0, 1, 4, 2, 3)


def decode_windows_float(paths: list[str], index: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """The same as float in [-1, 1] with its flow maps (what WindowToModelInputs gives)."""
    frames = frames_to_float(decode_windows_u8(paths, index))
    return frames, flow_maps(frames, time_dim=1)


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def summarize(times: dict[str, list[float]]) -> dict[str, dict]:
    return {k: {"median_ms": 1e3 * statistics.median(v), "p10_ms": 1e3 * percentile(v, 10),
                "p90_ms": 1e3 * percentile(v, 90)} for k, v in times.items()}


def measure_paths(args, work: Path) -> dict:
    """(a) and (b) on a dataset of args.frames frames at args.size."""
    root, build_s = build(work, args.frames, args.size, args.window, args.seed)
    paths = write_pngs(root, work / "png")
    png_bytes = sum(os.path.getsize(p) for p in paths)
    torch.manual_seed(args.seed)
    buffer = make_replay_buffer(root, "train", batch_size=args.batch, slice_len=args.window, model_inputs=False)
    buffer_float = make_replay_buffer(root, "train", batch_size=args.batch, slice_len=args.window)
    to_model_inputs = WindowToModelInputs(args.window)
    storage = buffer.storage
    slice_buffer = TensorDictReplayBuffer(
        storage=storage, batch_size=args.batch * args.window,
        sampler=SliceSampler(slice_len=args.window, trajectories=storage._fields["clip"].clone(),
                             strict_length=True, cache_values=True, truncated_key=None))
    plain_buffer = ReplayBuffer(storage=storage, sampler=buffer.sampler, batch_size=args.batch * args.window)
    times: dict[str, list[float]] = {k: [] for k, _ in ROWS}
    for r in range(args.warmup + args.repeats):
        tic = time.perf_counter()
        u8 = sample_windows(buffer)
        t_sample = time.perf_counter() - tic
        index = u8["index"].reshape(args.batch, args.window).numpy()
        fixed = u8.copy()  # shallow: the transform replaces "frame" in the copy, u8 keeps its uint8 frames
        tic = time.perf_counter()
        model_in = to_model_inputs(fixed)
        t_convert = time.perf_counter() - tic
        tic = time.perf_counter()
        to_model_inputs(sample_windows(buffer))
        t_trainer = time.perf_counter() - tic
        tic = time.perf_counter()
        sample_windows(buffer_float)
        t_buffer_float = time.perf_counter() - tic
        tic = time.perf_counter()
        storage.get(torch.from_numpy(index.reshape(-1)))
        t_gather = time.perf_counter() - tic
        tic = time.perf_counter()
        buffer.sampler.sample(storage, args.batch * args.window)
        t_draw = time.perf_counter() - tic
        tic = time.perf_counter()
        png_u8 = decode_windows_u8(paths, index)
        t_png_u8 = time.perf_counter() - tic
        # right after a decode, as the trainer's sample comes right after the previous repeat's decode: code
        # and data caches as cold for both samplers (a sample costs ~1.5x more cold than in a tight loop)
        tic = time.perf_counter()
        sample_windows(slice_buffer)
        t_slice = time.perf_counter() - tic
        tic = time.perf_counter()
        png_frames, png_flow = decode_windows_float(paths, index)
        t_png_float = time.perf_counter() - tic
        # right after a decode too, and one more decode after it, so that the next repeat's trainer sample
        # still comes right after a decode
        tic = time.perf_counter()
        storage.get(buffer.sampler.sample(storage, args.batch * args.window)[0]).reshape(args.batch, args.window)
        t_below_buffer = time.perf_counter() - tic
        decode_windows_u8(paths, index)
        tic = time.perf_counter()
        plain_buffer.sample().reshape(args.batch, args.window)
        t_plain = time.perf_counter() - tic
        decode_windows_u8(paths, index)  # so that the next repeat's trainer sample comes right after a decode
        if r == 0:
            if not (torch.equal(png_u8, u8["frame"]) and torch.equal(png_frames, model_in["frame"])
                    and torch.equal(png_flow, model_in["flow"])):
                raise AssertionError("the PNG side did not decode the sampled windows")
        if r >= args.warmup:
            for key, dt in (("sample_u8", t_sample), ("convert", t_convert), ("trainer", t_trainer),
                            ("buffer_float", t_buffer_float), ("gather", t_gather), ("draw", t_draw),
                            ("slice_u8", t_slice), ("png_u8", t_png_u8), ("below_buffer", t_below_buffer),
                            ("plain_buffer", t_plain),
                            ("png_float", t_png_float)):
                times[key].append(dt)
    return {"train_frames": len(paths), "png_mib": png_bytes / 2**20, "build_s": build_s, "times": summarize(times)}


def measure_step(args) -> dict:
    """(c) a cpu-preset generator-phase training step, median of args.step_repeats after one warm-up."""
    from bench_training_step import make_step

    from acvg_rl.training.setup import cpu_has_fast_bf16
    bf16 = cpu_has_fast_bf16()
    step = make_step("cpu", args.size, "generator", torch.bfloat16 if bf16 else None, True)
    step()
    times = []
    for _ in range(args.step_repeats):
        tic = time.perf_counter()
        step()
        times.append(time.perf_counter() - tic)
    return {"variant": "bf16+cl" if bf16 else "fp32+cl", "median_ms": 1e3 * statistics.median(times),
            "spread_ms": 1e3 * (max(times) - min(times)), "repeats": args.step_repeats}


def scaling_child(frames: int, size: int, window: int, batch: int, repeats: int, threads: int, seed: int,
                  workdir: str | None) -> dict:
    """(d) in a fresh process: build a dataset of `frames` frames, then time `repeats` trainer samples and
    read the process's memory before the buffer is made and after the samples."""
    torch.set_num_threads(threads)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    fields = ("VmRSS", "RssAnon", "RssFile")
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        root, build_s = build(Path(tmp), frames, size, window, seed)
        before = proc_status_kib(*fields)
        buffer = make_replay_buffer(root, "train", batch_size=batch, slice_len=window, model_inputs=False)
        to_model_inputs = WindowToModelInputs(window)
        made = proc_status_kib(*fields)
        times = []
        for i in range(repeats + 5):
            tic = time.perf_counter()
            to_model_inputs(sample_windows(buffer))
            if i >= 5:
                times.append(time.perf_counter() - tic)
        after = proc_status_kib(*fields)
        train = len(buffer.storage)
    return {"frames": frames, "train_frames": train, "size": size, "build_s": build_s,
            "median_ms": 1e3 * statistics.median(times), "p90_ms": 1e3 * percentile(times, 90),
            "kib_before": before, "kib_made": made, "kib_after": after,
            "growth_kib": {k: after.get(k, 0) - before.get(k, 0) for k in fields},
            "sampling_growth_kib": {k: after.get(k, 0) - made.get(k, 0) for k in fields}}


def measure_scaling(args) -> list[dict]:
    """(d): each dataset size in a fresh interpreter (`--scale-child`), so no size inherits another's memory."""
    rows = []
    for frames in args.scale_frames:
        command = [sys.executable, str(Path(__file__).resolve()), "--scale-child", str(frames), "--scale-size",
                   str(args.scale_size), "--window", str(args.window), "--batch", str(args.batch), "--repeats",
                   str(args.repeats), "--threads", str(args.threads), "--seed", str(args.seed)]
        if args.workdir:
            command += ["--workdir", str(args.workdir)]
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode:
            raise RuntimeError(f"bench_sampling --scale-child {frames} failed: {done.stderr.strip()[-2000:]}")
        row = json.loads(done.stdout.strip().splitlines()[-1])
        rows.append(row)
        g, s = row["growth_kib"], row["sampling_growth_kib"]
        print(f"(d) {frames:,} frames ({row['train_frames']:,} train) at {args.scale_size}x{args.scale_size}: "
              f"{row['median_ms']:.2f} ms / sample; RSS growth {g['VmRSS'] / 1024:.1f} MiB (anon "
              f"{g['RssAnon'] / 1024:.1f}, file {g['RssFile'] / 1024:.1f}), of it while sampling anon "
              f"{s['RssAnon'] / 1024:.1f}; build {row['build_s']:.1f} s", flush=True)
    return rows


def report(args, paths: dict, step: dict, scaling: list[dict], header: str) -> str:
    t = paths["times"]
    med = {k: v["median_ms"] for k, v in t.items()}
    b, w = args.batch, args.window
    lines = [SECTION, "",
             f"{header}. A [{b}, {w}] batch of {args.size}x{args.size} windows (the cpu preset's batch 8, K+T=15), "
             f"medians of {args.repeats} interleaved repeats after {args.warmup} warm-up, spread 10th-90th "
             f"percentile; torch and OpenCV at {args.threads} thread(s); warm page cache for the memory map "
             "and the PNGs alike.", "",
             f"Dataset: `build_dataset` of {args.frames:,} synthetic frames (a camera panning over a smooth random "
             f"texture + noise, 500-frame episodes, 10% test), {paths['train_frames']:,} train frames; their PNGs "
             f"{paths['png_mib']:.1f} MiB; build {paths['build_s']:.1f} s.", "",
             "| path | median ms / batch | p10 | p90 |", "|---|---:|---:|---:|"]
    lines += [f"| {label} | {t[k]['median_ms']:.2f} | {t[k]['p10_ms']:.2f} | {t[k]['p90_ms']:.2f} |" for k, label in ROWS]
    share = med["trainer"] / step["median_ms"]
    lines += ["", f"(c) One cpu-preset training step in the same process (`make_step` of bench_training_step.py, "
              f"generator phase, batch 8, K=5, T=10, {step['variant']}, {args.size}x{args.size}, "
              f"{args.threads} thread(s)): {step['median_ms']:.0f} ms (median of {step['repeats']}, spread "
              f"{step['spread_ms']:.0f} ms).", "",
              "| ratio | value | target |", "|---|---:|---|",
              f"| trainer's sample + conversion / training step | {100 * share:.2f}% | < 5% |",
              f"| trainer's uint8 sample alone / training step | {100 * med['sample_u8'] / step['median_ms']:.2f}% | |",
              f"| PNG uint8 decode / trainer's uint8 sample (same uint8 windows out) | "
              f"{med['png_u8'] / med['sample_u8']:.1f}x | >= 20x |",
              f"| PNG uint8 decode / the draw + gather without the replay buffer's layer | "
              f"{med['png_u8'] / med['below_buffer']:.1f}x | |",
              f"| PNG uint8 decode / torchrl's plain `ReplayBuffer` over the same storage and sampler | "
              f"{med['png_u8'] / med['plain_buffer']:.1f}x | |",
              f"| the SliceSampler buffer's sample / the trainer's (same uint8 windows out) | "
              f"{med['slice_u8'] / med['sample_u8']:.2f}x | |",
              f"| PNG decode + conversion / trainer's sample + conversion (same float frames and flows out) | "
              f"{med['png_float'] / med['trainer']:.1f}x | >= 20x |"]
    if scaling:
        lines += ["", f"(d) As the dataset grows ({args.scale_size}x{args.scale_size} frames, each size in a fresh "
                  f"process; memory from /proc/self/status, growth = after {args.repeats} trainer samples minus "
                  "before the buffer was made, \"while sampling\" = after the samples minus after the buffer was made; RssFile is the memory map's pages in the page cache, shared and "
                  "reclaimable, RssAnon the process's own memory):", "",
                  "| frames (train) | build s | median ms / sample | p90 | VmRSS growth MiB | RssAnon growth MiB | "
                  "of it while sampling | RssFile growth MiB | VmRSS after MiB |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in scaling:
            g = r["growth_kib"]
            lines.append(f"| {r['frames']:,} ({r['train_frames']:,}) | {r['build_s']:.1f} | {r['median_ms']:.2f} | "
                         f"{r['p90_ms']:.2f} | {g['VmRSS'] / 1024:.1f} | {g['RssAnon'] / 1024:.1f} | "
                         f"{r['sampling_growth_kib']['RssAnon'] / 1024:.1f} | "
                         f"{g['RssFile'] / 1024:.1f} | {r['kib_after'].get('VmRSS', 0) / 1024:.0f} |")
    lines += ["", "Reproduce: `python benchmarks/bench_sampling.py --write` (all benchmarks: "
              "`python benchmarks/run_all.py`)", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=4000, help="frames of the dataset for (a)-(c)")
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--window", type=int, default=15)
    p.add_argument("--repeats", type=int, default=200)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--step-repeats", type=int, default=5)
    p.add_argument("--scale-frames", nargs="*", type=int, default=None,
                   help="dataset sizes for (d) (default 10000 100000; --quick: 2000 10000); empty: skip it")
    p.add_argument("--scale-size", type=int, default=32, help="frame side of the (d) datasets")
    p.add_argument("--threads", type=int, default=1, help="torch and OpenCV threads")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workdir", type=Path, default=None, help="where to build (default: a temporary folder)")
    p.add_argument("--scale-child", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--quick", action="store_true", help="1,000 frames, 20 repeats, (d) at 2,000 and 10,000: a smoke run")
    p.add_argument("--results-dir", type=Path, default=HERE, help="where --write puts results.md and the JSON")
    p.add_argument("--write", action="store_true", help=f"update {RESULTS.name} and write results_sampling.json")
    args = p.parse_args(argv)
    if args.quick:
        args.frames, args.repeats, args.warmup, args.step_repeats = 1000, 20, 3, 2
        args.scale_frames = [2000, 10000] if args.scale_frames is None else args.scale_frames
    elif args.scale_frames is None:
        args.scale_frames = [10_000, 100_000]
    if args.scale_child is not None:  # one (d) measurement; its JSON on the last line for the parent
        print(json.dumps(scaling_child(args.scale_child, args.scale_size, args.window, args.batch, args.repeats,
                                       args.threads, args.seed, str(args.workdir) if args.workdir else None)))
        return {}
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    header = machine_header(args.threads)
    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        paths = measure_paths(args, Path(tmp))
    for k, label in ROWS:
        print(f"{label}: {paths['times'][k]['median_ms']:.2f} ms", flush=True)
    step = measure_step(args)
    print(f"(c) training step {step['variant']}: {step['median_ms']:.0f} ms", flush=True)
    scaling = measure_scaling(args) if args.scale_frames else []
    text = report(args, paths, step, scaling, header + (" (--quick: small sizes, few repeats)" if args.quick else ""))
    print(text)
    result = {"header": header, "quick": args.quick, "args": {k: str(v) for k, v in vars(args).items()},
              "paths": paths, "step": step, "scaling": scaling}
    if args.write:
        args.results_dir.mkdir(parents=True, exist_ok=True)
        write_section(args.results_dir / "results.md", text)
        (args.results_dir / "results_sampling.json").write_text(json.dumps(result, indent=1))
        print(f"wrote {SECTION!r} of {args.results_dir / 'results.md'} and results_sampling.json")
    return result


if __name__ == "__main__":
    main()
