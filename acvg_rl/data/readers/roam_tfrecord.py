"""The RoAM release in TFRecord form, read without TensorFlow.

Layout (either folder may be missing, not both; the split comes from the folder)::

    root/train_tfrecords/*.tfrecord
    root/test_tfrecords/*.tfrecord

Every record is a ``tf.train.Example`` with three bytes features, each one ``tf.io.serialize_tensor``
``TensorProto``:

- ``image_left``: uint8 [T, H, W, 4], the left ZED camera's RGBA frames (H = W = 256 in the release;
  any size is read);
- ``action``: float32 [T, 1, 2], per frame ``[v / 0.1, w / 1.8]`` (forward velocity in m/s and turn
  rate in rad/s, already normalized);
- ``folder_name``: a string scalar, the ``.../processed/<split>/date_*/<location>/Zed_NNNN`` folder the
  sequence was cut from.

A file may hold several records; a record holds one continuous sequence. Frames are consecutive camera
frames, ``ROAM_TIME_STEP`` (1/30 s) apart: the raw recordings' ``timestamp.txt`` files tick at 30 Hz for
the frames and at 10 Hz (one action line per 3 frames) for the controls.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from acvg_rl.data.episode import ROAM_ACTION_NORMALIZERS, Episode
from acvg_rl.data.errors import DataError
from acvg_rl.data.readers.png_csv import first_non_finite, natural_key
from acvg_rl.data.readers.tensor_proto import parse_tensor_proto
from acvg_rl.data.readers.tfrecord import iter_tfrecord, parse_example_views

#: Seconds between two consecutive RoAM frames (the ZED camera's 30 Hz).
ROAM_TIME_STEP = 1.0 / 30.0
SPLIT_FOLDERS = {"train": "train_tfrecords", "test": "test_tfrecords"}


def _one_bytes(features: dict, name: str, where: str) -> memoryview:
    if name not in features:
        raise DataError(f"{where}: missing feature {name!r}; expected image_left, action and folder_name "
                        f"(found {sorted(features)})")
    value = features[name]
    if not isinstance(value, list) or len(value) != 1:
        kind = f"{len(value)} bytes values" if isinstance(value, list) else f"a numeric list of {len(value)}"
        raise DataError(f"{where}: feature {name!r} must be one bytes value (a serialized tensor), got {kind}")
    return value[0]


def _tensor(features: dict, name: str, where: str):
    where = f"{where}: feature {name!r}"
    return parse_tensor_proto(_one_bytes(features, name, where), where, copy=False), where


def _records(path: Path) -> Iterator[dict[str, Any]]:
    """Validated records as read-only views into the record bytes (no second copy of the frames)."""
    for index, data in enumerate(iter_tfrecord(path)):
        where = f"{path}: record {index}"
        features = parse_example_views(data, where)
        frames, fwhere = _tensor(features, "image_left", where)
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 4:
            raise DataError(f"{fwhere}: expected uint8 [T,H,W,4] RGBA frames, got {frames.dtype} {list(frames.shape)}")
        actions, awhere = _tensor(features, "action", where)
        if actions.dtype != np.float32 or actions.ndim != 3 or actions.shape[1:] != (1, 2):
            raise DataError(f"{awhere}: expected float32 [T,1,2] normalized actions, got {actions.dtype} "
                            f"{list(actions.shape)}")
        if len(frames) != len(actions):
            raise DataError(f"{where}: {len(frames)} frames but {len(actions)} actions; expected one action per frame")
        bad = first_non_finite(actions)
        if bad is not None:
            raise DataError(f"{awhere}: action at frame {bad} is NaN or infinite: {actions[bad].ravel().tolist()}")
        name, nwhere = _tensor(features, "folder_name", where)
        if name.dtype != object or name.size != 1:
            raise DataError(f"{nwhere}: expected one string, got {name.dtype} {list(name.shape)}")
        try:
            folder_name = name.reshape(()).item().decode("utf-8")
        except UnicodeDecodeError as e:
            raise DataError(f"{nwhere}: not UTF-8 text: {e}") from e
        yield {"frames_rgba": frames, "actions": actions, "folder_name": folder_name,
               "file": str(path), "record": index}


def read_roam_tfrecord_records(path: str | os.PathLike) -> Iterator[dict[str, Any]]:
    """Yield each record of one RoAM TFRecord file as stored, validated.

    Each dict holds ``frames_rgba`` uint8 [T,H,W,4], ``actions`` float32 [T,1,2], ``folder_name`` (str),
    ``file`` and ``record`` (its index in the file).
    """
    for rec in _records(Path(path)):
        yield {**rec, "frames_rgba": rec["frames_rgba"].copy(), "actions": rec["actions"].copy()}


def _tail(folder_name: str, parts: int = 3) -> str:
    """``date_*/<location>/Zed_NNNN`` of a folder name: the readable, identifying part."""
    return "/".join([p for p in folder_name.replace("\\", "/").split("/") if p][-parts:])


def tfrecord_files(root: Path) -> list[tuple[str, Path]]:
    """``[(split, file)]`` of a RoAM TFRecord root, train first, files in natural order."""
    folders = [(split, root / name) for split, name in SPLIT_FOLDERS.items() if (root / name).is_dir()]
    if not folders:
        raise DataError(f"{root}: expected {'/ and/or '.join(SPLIT_FOLDERS.values())}/ with *.tfrecord files")
    files = [(split, p) for split, folder in folders
             for p in sorted(folder.glob("*.tfrecord"), key=lambda p: natural_key(p.name))]
    if not files:
        raise DataError(f"{root}: no *.tfrecord files in {', '.join(str(f) for _, f in folders)}")
    return files


def read_roam_tfrecord(root: str | os.PathLike) -> Iterator[Episode]:
    """Yield one validated RGB :class:`Episode` per record of a RoAM TFRecord root (layout in the module docstring)."""
    files = tfrecord_files(Path(root))
    total = 0
    for split, path in files:
        count = 0
        for rec in _records(path):
            count += 1
            i, folder_name = rec["record"], rec["folder_name"]
            tail = _tail(folder_name)
            yield Episode(
                frames=np.ascontiguousarray(rec["frames_rgba"][..., :3]),  # drop alpha: the one copy of frames
                actions=rec["actions"].reshape(-1, 2).copy(),
                source="roam-tfrecord",
                episode_id=f"{split}/{path.stem}#{i}" + (f":{tail}" if tail else ""),
                split=split,
                action_normalizers=ROAM_ACTION_NORMALIZERS,
                time_step=ROAM_TIME_STEP,
                extra={"folder_name": folder_name, "file": str(path), "record": i},
            )
        if count == 0:
            warnings.warn(f"{path}: holds no records ({path.stat().st_size} bytes); nothing read from it",
                          stacklevel=2)
        total += count
    if total == 0:
        raise DataError(f"{root}: none of the {len(files)} .tfrecord files holds a record "
                        f"(first: {files[0][1]}); nothing to read")
