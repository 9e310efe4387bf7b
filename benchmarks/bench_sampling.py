"""Sampling a training batch from a built dataset vs decoding the same windows from PNG files.

Builds a synthetic dataset of realistic size (default: 4000 64x64 frames in 40 episodes of a camera panning
over a smooth texture, so the PNGs compress like camera images rather than noise) with ``build_dataset``,
writes its train frames once as one PNG per frame, then times, in one process, interleaved, with medians
over repeats:

- buffer: ``sample_windows(make_replay_buffer(...))``: a [8, 15] batch of windows from the memory-mapped
  LazyMemmapStorage, including the SliceSampler's index draw, the uint8 -> float conversion and the flow
  maps (more work than the PNG side, so the ratio is conservative);
- png: ``cv2.imread`` of the same 8 x 15 files + BGR -> RGB + stacking + the same float conversion;
- breakdown rows (uint8 gather vs uint8 decode) and two faster alternatives to the buffer's gather.

Both sides read warm files (the OS page cache holds the PNGs and the memory map alike): this compares
decoding, not the disk. The PNG side is checked to produce the very same frames as the buffer.

    python benchmarks/bench_sampling.py                 # prints the result, updates benchmarks/results.md
    python benchmarks/bench_sampling.py --no-write      # prints only
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import statistics
import sys
import tempfile
import time
import warnings
from datetime import date
from pathlib import Path

import cv2
import numpy as np
import torch

from acvg_rl.data.dataset import BuildOptions, build_dataset, load_storage, make_replay_buffer, sample_windows
from acvg_rl.data.episode import Episode
from acvg_rl.data.transforms import frames_to_float

RESULTS = Path(__file__).resolve().parent / "results.md"
SECTION = "## Sampling (bench_sampling.py)"
ROWS = (
    ("buffer", "replay buffer: `sample_windows` (sampler + gather + float + flows)"),
    ("png", "PNG: `cv2.imread` + BGR->RGB + stack + float"),
    ("gather", "breakdown: uint8 `storage.get(index)` of the same rows"),
    ("png_u8", "breakdown: uint8 `cv2.imread` + stack of the same files"),
    ("index_select", "alternative: `torch.index_select` on the memory-mapped frames"),
    ("lean", "alternative: the buffer with `SliceSampler(truncated_key=None)`"),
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


def decode_windows(paths: list[str], index: np.ndarray) -> torch.Tensor:
    """[B, L] storage rows -> float [B, L, 3, H, W] frames in [-1, 1], decoded from the PNG files."""
    images = [cv2.cvtColor(cv2.imread(paths[i], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) for i in index.reshape(-1)]
    stacked = np.stack(images).reshape(*index.shape, *images[0].shape)
    return frames_to_float(torch.from_numpy(stacked).permute(0, 1, 4, 2, 3))


def run(args: argparse.Namespace, work: Path) -> dict:
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        root = build_dataset(synthetic_episodes(args.frames, args.episodes, args.size, args.seed), work / "ds",
                             BuildOptions(image_size=args.size, train_window=args.window), progress=False)
    build_s = time.perf_counter() - t0
    paths = write_pngs(root, work / "png")
    png_bytes = sum(os.path.getsize(p) for p in paths)

    torch.manual_seed(args.seed)
    buffer = make_replay_buffer(root, "train", batch_size=args.batch, slice_len=args.window)
    # the same buffer with the SliceSampler told not to look up done/truncated flags: by default it gathers
    # every sampled row a second time (frames included) just to read those keys, which the dataset lacks
    lean = make_replay_buffer(root, "train", batch_size=args.batch, slice_len=args.window)
    lean._sampler.truncated_key = None
    storage = buffer.storage
    frames = storage._storage["frame"]
    times: dict[str, list[float]] = {k: [] for k in ("buffer", "png", "lean", "gather", "index_select", "png_u8")}
    for r in range(args.warmup + args.repeats):
        t0 = time.perf_counter()
        batch = sample_windows(buffer)
        t1 = time.perf_counter()
        index = batch["index"].reshape(args.batch, args.window).numpy()
        t2 = time.perf_counter()
        decoded = decode_windows(paths, index)
        t3 = time.perf_counter()
        flat = torch.from_numpy(index.reshape(-1))
        storage.get(flat)
        t4 = time.perf_counter()
        torch.index_select(frames, 0, flat)
        t5 = time.perf_counter()
        np.stack([cv2.imread(paths[i], cv2.IMREAD_COLOR) for i in index.reshape(-1)])
        t6 = time.perf_counter()
        sample_windows(lean)
        t7 = time.perf_counter()
        if r == 0 and not torch.equal(decoded, batch["frame"]):
            raise AssertionError("the PNG side did not decode the sampled windows")
        if r >= args.warmup:
            for key, dt in (("buffer", t1 - t0), ("png", t3 - t2), ("gather", t4 - t3), ("index_select", t5 - t4),
                            ("png_u8", t6 - t5), ("lean", t7 - t6)):
                times[key].append(dt)
    med = {k: 1e3 * statistics.median(v) for k, v in times.items()}
    p90 = {k: 1e3 * float(np.percentile(v, 90)) for k, v in times.items()}
    return {"train_frames": len(paths), "png_mib": png_bytes / 2**20, "build_s": build_s, "median_ms": med,
            "p90_ms": p90, "ratio": med["png"] / med["buffer"], "ratio_u8": med["png_u8"] / med["gather"]}


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def report(args: argparse.Namespace, res: dict, command: str) -> str:
    b, w = args.batch, args.window
    return "\n".join([
        SECTION,
        "",
        f"A [{b}, {w}] batch of {args.size}x{args.size} windows: `sample_windows(make_replay_buffer(...))` on the "
        f"built LazyMemmapStorage vs `cv2.imread` of the same {b}x{w} PNG files + stacking + float conversion "
        f"(warm page cache; medians of {args.repeats} interleaved repeats after {args.warmup} warm-up).",
        "",
        f"Dataset: built with `build_dataset` from {args.frames} synthetic frames ({args.episodes} episodes of a "
        f"camera panning over a smooth texture, 10% test), {res['train_frames']} train frames kept in 50-frame "
        f"clips; their PNGs {res['png_mib']:.1f} MiB; build {res['build_s']:.1f} s.",
        "",
        "| path | median ms / batch | p90 ms |",
        "|---|---|---|",
        *(f"| {label} | {res['median_ms'][k]:.2f} | {res['p90_ms'][k]:.2f} |" for k, label in ROWS),
        "",
        f"**PNG decode / buffer sample = {res['ratio']:.1f}x** (measured {date.today().isoformat()}, "
        f"{cpu_name()}, {os.cpu_count()} logical CPUs shared with other jobs, torch and OpenCV at "
        f"{args.threads} thread(s), torch {torch.__version__}, OpenCV {cv2.__version__}). "
        f"uint8 only (storage gather vs imread + stack): {res['ratio_u8']:.1f}x.",
        "",
        "Reproduce:",
        "",
        "```",
        command,
        "```",
        "",
    ])


def write_section(text: str, path: Path = RESULTS) -> None:
    """Replace (or append) this benchmark's section of results.md, leaving the other sections alone."""
    old = path.read_text() if path.exists() else "# Benchmark results\n"
    start = old.find(SECTION + "\n")
    text = text.rstrip("\n") + "\n"
    if start < 0:
        new = old.rstrip("\n") + "\n\n" + text
    else:
        end = old.find("\n## ", start + len(SECTION))
        new = old[:start] + text + ("\n" + old[end + 1:] if end >= 0 else "")
    path.write_text(new)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=4000, help="frames in the dataset (train + test)")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--window", type=int, default=15)
    p.add_argument("--repeats", type=int, default=200)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--threads", type=int, default=1, help="torch and OpenCV threads")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workdir", type=Path, default=None, help="where to build (default: a temporary folder)")
    p.add_argument("--no-write", action="store_true", help=f"do not update {RESULTS.name}")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    import logging

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        res = run(args, Path(tmp))
    command = "python benchmarks/bench_sampling.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv) if a != "--no-write")
    text = report(args, res, command)
    print(text)
    if not args.no_write:
        write_section(text)
        print(f"written to {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
