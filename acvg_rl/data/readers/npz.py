"""Users' own robots: one ``.npz`` file per episode.

Layout (split from the folder; without ``train/`` and ``test/`` every ``root/*.npz`` is train)::

    root/train/<episode>.npz
    root/test/<episode>.npz
    # or
    root/<episode>.npz

Each file (``np.savez`` / ``np.savez_compressed``, no pickled objects) holds:

- ``frames``: uint8 [T, H, W, 3], RGB;
- ``actions``: float32 [T, m], already normalized (raw / normalizer), row t applied when frame t was seen;
- optionally ``time_step``: the seconds between frames, a scalar (or one-element array).

Write one with ``np.savez(path, frames=frames, actions=actions.astype(np.float32), time_step=0.1)``.
Any deviation raises :class:`DataError` naming the file.
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from acvg_rl.data.episode import Episode
from acvg_rl.data.errors import DataError
from acvg_rl.data.readers.png_csv import SPLITS, check_normalizers, first_non_finite, natural_key, split_folders

DEFAULT_TIME_STEP = 0.1


_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip's first local header, or an empty zip
_NPY_MAGIC = b"\x93NUMPY"


def _check_signature(path: Path) -> None:
    """Name what the file is before numpy guesses (it would call any non-zip, non-.npy file pickled data)."""
    try:
        with open(path, "rb") as f:
            head = f.read(6)
    except OSError as e:
        raise DataError(f"{path}: cannot read as .npz: {e}") from e
    if head.startswith(_NPY_MAGIC):
        raise DataError(f"{path}: expected an .npz archive (np.savez), got a single .npy array")
    if not head.startswith(_ZIP_MAGIC):
        what = "an empty file" if not head else f"a file starting with {head!r}"
        raise DataError(f"{path}: not an .npz archive (no zip signature; {what}); write one with np.savez")


def _load(path: Path) -> tuple[np.ndarray, np.ndarray, float]:
    _check_signature(path)
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise DataError(f"{path}: expected an .npz archive (np.savez), got a single array")
        with z:
            missing = [k for k in ("frames", "actions") if k not in z.files]
            if missing:
                raise DataError(f"{path}: missing key(s) {missing}; expected 'frames' uint8 [T,H,W,3] and "
                                f"'actions' float32 [T,m] (found {sorted(z.files)})")
            frames, actions = z["frames"], z["actions"]
            time_step = z["time_step"] if "time_step" in z.files else None
    except DataError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        # ValueError covers object arrays (allow_pickle=False) and malformed members.
        raise DataError(f"{path}: cannot read as .npz: {e}") from e
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise DataError(f"{path}: 'frames' must be uint8 [T,H,W,3] RGB, got {frames.dtype} {list(frames.shape)}")
    if actions.dtype != np.float32 or actions.ndim != 2:
        raise DataError(f"{path}: 'actions' must be float32 [T,m] (normalized), got {actions.dtype} "
                        f"{list(actions.shape)}")
    if len(frames) != len(actions):
        raise DataError(f"{path}: {len(frames)} frames but {len(actions)} actions; expected one action per frame")
    bad = first_non_finite(actions)
    if bad is not None:
        raise DataError(f"{path}: action at frame {bad} is NaN or infinite: {actions[bad].tolist()}")
    if time_step is None:
        step = DEFAULT_TIME_STEP
    else:
        if time_step.size != 1 or not np.issubdtype(time_step.dtype, np.number):
            raise DataError(f"{path}: 'time_step' must be one number (seconds between frames), got "
                            f"{time_step.dtype} {list(time_step.shape)}")
        step = float(time_step.reshape(()))
        if not (math.isfinite(step) and step > 0):
            raise DataError(f"{path}: 'time_step' must be positive and finite, got {step}")
    return frames, actions, step


def read_npz(root: str | os.PathLike, action_normalizers: Sequence[float] | None = None) -> Iterator[Episode]:
    """Yield one validated :class:`Episode` per ``.npz`` file (layout in the module docstring).

    ``action_normalizers`` (one per action dimension) are recorded in every episode so that actions can
    be turned back into robot units; the stored actions must already be normalized.
    """
    root = Path(root)
    splits = split_folders(root, "npz")
    if splits[0][1] != root:
        stray = sorted(root.glob("*.npz"))
        if stray:  # half-migrated layouts would otherwise lose episodes without a word
            raise DataError(f"{root}: has train/ or test/ and also .npz files at the top ({stray[0].name}, ...); "
                            f"put every episode inside train/ or test/")
    count = 0
    for split, folder in splits:
        for path in sorted(folder.glob("*.npz"), key=lambda p: natural_key(p.name)):
            frames, actions, step = _load(path)
            count += 1
            yield Episode(frames=frames, actions=actions, source="npz", episode_id=f"{split}/{path.stem}",
                          split=split, time_step=step,
                          action_normalizers=check_normalizers(action_normalizers, actions.shape[1], str(path)),
                          extra={"file": str(path)})
    if count == 0:
        where = " or ".join(f"{root / s}/*.npz" for s in SPLITS)
        raise DataError(f"{root}: no .npz episodes found; expected {where} or {root}/*.npz")
