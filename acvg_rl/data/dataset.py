"""A built dataset: (frame, action) clips in TorchRL LazyMemmapStorage, one storage per split.

Layout of a dataset folder::

    DIR/metadata.json           written last: its presence marks a complete build
    DIR/{train,test}/            a LazyMemmapStorage dump (memory-mapped, loads without copying)

Each storage row is one frame: "frame" uint8 [3, H, W], "action" float32 [m], "episode" (index of the
source episode), "clip" (global clip id, the SliceSampler's trajectory key) and "t" (frame index in the
source episode, after the frame stride). Flow maps are computed from the sampled window (transforms.py).
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyMemmapStorage, SliceSampler, TensorDictReplayBuffer
from tqdm.auto import tqdm

from acvg_rl.data.episode import Episode
from acvg_rl.data.errors import DataError
from acvg_rl.data.preprocess import clip_bounds, preprocess_episode
from acvg_rl.data.transforms import ActionNoise, WindowToModelInputs

METADATA_FILE = "metadata.json"
SPLITS = ("train", "test")
FORMAT_VERSION = 1


@dataclass(frozen=True)
class BuildOptions:
    """How episodes become clips. Window lengths: K context + T predicted frames (5+10 train, 5+20 test)."""

    image_size: int = 64
    clip_length: int = 50
    clip_gap: int = 10
    frame_stride: int = 1
    train_window: int = 15
    test_window: int = 25

    def min_length(self, split: str) -> int:
        return self.train_window if split == "train" else self.test_window


def _fsync_write(path: Path, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def build_dataset(
    episodes: Iterable[Episode],
    output: str | Path,
    options: BuildOptions = BuildOptions(),
    *,
    overwrite: bool = False,
    progress: bool = True,
    total: int | None = None,
) -> Path:
    """Preprocess `episodes` into clips and write a dataset folder at `output`.

    The build goes to a hidden ``.NAME.partial`` folder that is renamed into place only once complete,
    so a killed build never leaves a folder that loads; running it again starts that folder afresh.
    A clip shorter than its split's window is skipped with a warning naming it; it is an error if no
    window is left at all.
    """
    output = Path(output)
    if (output / METADATA_FILE).exists() and not overwrite:
        raise DataError(f"{output}: a complete dataset is already there; pass overwrite=True (--overwrite) to rebuild")
    if output.exists() and not (output / METADATA_FILE).exists() and (not output.is_dir() or any(output.iterdir())):
        # the build replaces the output folder at the end: never delete something that is not a dataset
        raise DataError(f"{output}: exists and is not a dataset folder; refusing to replace it "
                        f"(choose a new or empty folder)")
    partial = output.parent / f".{output.name}.partial"
    if partial.exists():
        shutil.rmtree(partial)  # a build that was killed: start it again
    try:
        metadata = _write_partial(episodes, partial, output, options, progress, total)
    except DataError:
        shutil.rmtree(partial, ignore_errors=True)  # bad input is not an interrupted build: leave nothing
        raise
    _fsync_write(partial / METADATA_FILE, json.dumps(metadata, indent=1))
    if output.exists():
        shutil.rmtree(output)
    os.replace(partial, output)
    return output


def _write_partial(episodes: Iterable[Episode], partial: Path, output: Path, options: BuildOptions, progress: bool,
                   total: int | None) -> dict[str, Any]:
    """Write every split's storage into `partial`; returns the metadata (written last by the caller)."""
    chunks = partial / "chunks"
    chunks.mkdir(parents=True)
    counts = {s: {"frames": 0, "clips": 0, "episodes": 0} for s in SPLITS}
    chunk_files: dict[str, list[Path]] = {s: [] for s in SPLITS}
    skipped: list[str] = []
    sources, normalizers, time_steps, action_dims = set(), set(), set(), set()
    bar = tqdm(episodes, total=total, desc=f"building {output.name}", unit="episode", disable=not progress)
    for episode_index, raw in enumerate(bar):
        episode = preprocess_episode(raw, options.image_size, options.frame_stride)
        bounds = clip_bounds(len(episode), options.clip_length, options.clip_gap, options.min_length(episode.split))
        if not bounds:
            msg = (f"skipping {episode.episode_id!r} ({episode.source}, split {episode.split}): "
                   f"{len(episode)} frames, shorter than one {options.min_length(episode.split)}-frame window")
            warnings.warn(msg, stacklevel=2)
            skipped.append(episode.episode_id)
            continue
        sources.add(episode.source)
        normalizers.add(tuple(episode.action_normalizers))
        time_steps.add(round(episode.time_step, 9))
        action_dims.add(episode.action_dim)
        if len(action_dims) > 1:
            raise DataError(f"episode {episode.episode_id!r}: action dimension {episode.action_dim}, "
                            f"but earlier episodes have {sorted(action_dims - {episode.action_dim})}")
        split = episode.split
        for start, stop in bounds:
            path = chunks / f"{split}_{len(chunk_files[split]):07d}.npz"
            np.savez(path, frames=episode.frames[start:stop], actions=episode.actions[start:stop],
                     episode=episode_index, start=start)
            chunk_files[split].append(path)
            counts[split]["frames"] += stop - start
            counts[split]["clips"] += 1
        counts[split]["episodes"] += 1
    if not any(c["clips"] for c in counts.values()):
        raise DataError(f"{output}: no episode is long enough for one window "
                        f"(train {options.train_window}, test {options.test_window} frames); skipped {skipped}")

    clip_id = 0
    for split in SPLITS:
        n = counts[split]["frames"]
        if n == 0:
            warnings.warn(f"{output}: the {split} split is empty", stacklevel=2)
            continue
        storage = LazyMemmapStorage(n, scratch_dir=partial / split)
        cursor = 0
        for path in tqdm(chunk_files[split], desc=f"writing {split}", unit="clip", disable=not progress):
            with np.load(path) as chunk:
                frames, actions = chunk["frames"], chunk["actions"]
                length = frames.shape[0]
                row = TensorDict(
                    frame=torch.from_numpy(np.ascontiguousarray(frames.transpose(0, 3, 1, 2))),
                    action=torch.from_numpy(actions),
                    episode=torch.full((length,), int(chunk["episode"]), dtype=torch.int64),
                    clip=torch.full((length,), clip_id, dtype=torch.int64),
                    t=torch.arange(int(chunk["start"]), int(chunk["start"]) + length, dtype=torch.int64),
                    batch_size=[length],
                )
            storage.set(range(cursor, cursor + length), row)
            cursor += length
            clip_id += 1
            path.unlink()
        storage.dumps(partial / split)
        del storage
    shutil.rmtree(chunks)

    (normalizer,) = normalizers if len(normalizers) == 1 else (None,)
    metadata = {
        "format_version": FORMAT_VERSION,
        "source": sorted(sources)[0] if len(sources) == 1 else sorted(sources),
        "image_size": [options.image_size, options.image_size],
        "action_dim": action_dims.pop(),
        "action_normalizers": list(normalizer) if normalizer else None,
        "time_step": time_steps.pop() if len(time_steps) == 1 else sorted(time_steps),
        "options": options.__dict__,
        "num_episodes": sum(c["episodes"] for c in counts.values()),
        "num_frames": sum(c["frames"] for c in counts.values()),
        "num_clips": sum(c["clips"] for c in counts.values()),
        "splits": counts,
        "skipped_episodes": skipped,
    }
    return metadata


def read_metadata(root: str | Path) -> dict[str, Any]:
    """The metadata of a complete dataset; a DataError if the folder is not one (or an interrupted build)."""
    root = Path(root)
    path = root / METADATA_FILE
    if not path.exists():
        hint = " (an interrupted build? run the build again)" if (root.parent / f".{root.name}.partial").exists() else ""
        raise DataError(f"{root}: not a built dataset, {METADATA_FILE} is missing{hint}")
    try:
        metadata = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DataError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(metadata, dict):
        raise DataError(f"{path}: expected a JSON object, got {type(metadata).__name__}")
    if metadata.get("format_version") != FORMAT_VERSION:
        raise DataError(f"{path}: format_version {metadata.get('format_version')}, expected {FORMAT_VERSION}")
    return metadata


def load_storage(root: str | Path, split: str) -> LazyMemmapStorage:
    """Memory-map one split's storage (no copy, no decoding)."""
    root = Path(root)
    metadata = read_metadata(root)
    n = metadata["splits"][split]["frames"]
    if n == 0:
        raise DataError(f"{root}: the {split} split is empty")
    storage = LazyMemmapStorage(n, scratch_dir=root / split, existsok=True)
    storage.loads(root / split)
    return storage


def make_replay_buffer(
    root: str | Path,
    split: str = "train",
    *,
    batch_size: int = 8,
    slice_len: int = 15,
    action_noise: float = 0.0,
    noise_seed: int = 0,
) -> TensorDictReplayBuffer:
    """A replay buffer over a built dataset that samples `batch_size` windows of `slice_len` frames,
    never across a clip boundary, with "frame" (float, [-1, 1]), "flow", "action", "episode", "clip"
    and "t". The sample is flat [batch_size * slice_len], as SliceSampler's are: use
    ``sample_windows(buffer)`` (or ``.reshape(batch_size, slice_len)``) for [B, L]."""
    storage = load_storage(root, split)
    # truncated_key=None: clips carry no done flags, and looking for them would read every frame twice.
    sampler = SliceSampler(slice_len=slice_len, traj_key="clip", strict_length=True, cache_values=True,
                           truncated_key=None)
    buffer = TensorDictReplayBuffer(storage=storage, sampler=sampler, batch_size=batch_size * slice_len)
    buffer.append_transform(WindowToModelInputs(slice_len))
    if action_noise > 0:
        buffer.append_transform(ActionNoise(action_noise, seed=noise_seed))
    return buffer


def sample_windows(buffer: TensorDictReplayBuffer) -> TensorDict:
    """One [B, L] batch of windows from a buffer made by `make_replay_buffer`."""
    slice_len = buffer.sampler.slice_len
    return buffer.sample().reshape(-1, slice_len)


def window_starts(root: str | Path, split: str = "test", *, window: int = 25, stride: int = 1,
                  max_windows: int | None = None) -> list[int]:
    """Storage rows where the evaluation windows begin: each clip cut into consecutive, non-overlapping
    spans of (window - 1) * stride + 1 rows."""
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    storage = load_storage(root, split)
    clip = storage.get(slice(None)).get("clip").clone()  # a memory-mapped view: reads one column only
    span = (window - 1) * stride + 1
    starts = []
    boundaries = torch.nonzero(torch.diff(clip, prepend=clip[:1] - 1)).flatten().tolist() + [len(clip)]
    for begin, end in zip(boundaries[:-1], boundaries[1:]):
        starts.extend(range(begin, end - span + 1, span))
    return starts[:max_windows] if max_windows is not None else starts


def iter_windows(
    root: str | Path,
    split: str = "test",
    *,
    window: int = 25,
    batch_size: int = 8,
    max_windows: int | None = None,
    stride: int = 1,
) -> Iterator[TensorDict]:
    """Deterministic evaluation windows of `window` frames, yielded as [B, window] batches of model inputs.

    stride > 1 takes every stride-th frame of the built dataset: a test sampling interval `stride` times the
    training one (the paper's doubled-interval study, stride=2), without rebuilding the dataset. Flows are
    computed between the frames taken. Action noise for evaluation belongs to the models' inputs only, so it
    is added by the evaluation (acvg_rl.evaluation.evaluate.collect), not here.
    """
    storage = load_storage(root, split)
    starts = window_starts(root, split, window=window, stride=stride, max_windows=max_windows)
    to_inputs = WindowToModelInputs(window)
    offsets = torch.arange(window) * stride
    for i in range(0, len(starts), batch_size):
        idx = torch.cat([s + offsets for s in starts[i:i + batch_size]])
        yield to_inputs(storage.get(idx).clone()).reshape(-1, window)
