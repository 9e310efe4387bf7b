"""Atomic, verifiable checkpoints that load with ``torch.load(weights_only=True)``.

Each checkpoint is ``ckpt_<seq>.pt`` plus ``ckpt_<seq>.pt.sha256``; both are written to a temporary file,
fsynced and renamed, the hash last, so a checkpoint counts only once it is complete. Loading walks back
from the newest to the first one whose hash matches and which unpickles (tensors, numbers, strings, lists
and dicts only: a checkpoint from someone else cannot run code).
"""

from __future__ import annotations

import hashlib
import io
import os
import re
import warnings
from pathlib import Path
from typing import Any

import torch

_NAME = re.compile(r"^ckpt_(\d{8})\.pt$")


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_checkpoint(directory: str | Path, state: dict[str, Any], keep: int = 3) -> Path:
    """Write `state` as the next checkpoint in `directory` and keep the newest `keep` of them."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    existing = list_checkpoints(directory)
    seq = int(_NAME.match(existing[-1].name).group(1)) + 1 if existing else 0
    path = save_named_checkpoint(directory / f"ckpt_{seq:08d}.pt", state)
    for old in list_checkpoints(directory)[:-keep] if keep > 0 else []:
        old.with_name(old.name + ".sha256").unlink(missing_ok=True)
        old.unlink(missing_ok=True)
    return path


def save_named_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write `state` to `path` (atomic, with its .sha256) outside the rotation: e.g. the end of a phase, which
    `phases.only=NEXT init_checkpoint=PATH` starts from and which `keep` must not delete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    torch.save(state, buffer)
    data = buffer.getvalue()
    _atomic_write(path, data)
    _atomic_write(path.with_name(path.name + ".sha256"), hashlib.sha256(data).hexdigest().encode())
    _fsync_dir(path.parent)
    return path


def list_checkpoints(directory: str | Path) -> list[Path]:
    """Checkpoint files in `directory`, oldest first (complete or not)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if _NAME.match(p.name))


def load_checkpoint_file(path: str | Path) -> dict[str, Any]:
    """Verify one checkpoint against its hash and load it with weights_only=True; ValueError if invalid."""
    path = Path(path)
    digest_path = path.with_name(path.name + ".sha256")
    if not digest_path.exists():
        raise ValueError(f"{path}: no {digest_path.name} beside it (an incomplete write)")
    data = path.read_bytes()
    if hashlib.sha256(data).hexdigest() != digest_path.read_text().strip():
        raise ValueError(f"{path}: contents do not match {digest_path.name} (corrupted)")
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means "not a valid checkpoint"
        raise ValueError(f"{path}: cannot be loaded with weights_only=True ({e})") from None


def load_latest_checkpoint(directory: str | Path) -> tuple[dict[str, Any], Path] | None:
    """The newest valid checkpoint in `directory` (warning about each invalid newer one), or None."""
    for path in reversed(list_checkpoints(directory)):
        try:
            return load_checkpoint_file(path), path
        except ValueError as e:
            warnings.warn(f"skipping checkpoint: {e}", stacklevel=2)
    return None
