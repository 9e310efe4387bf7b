"""Test-side writers of the RoAM formats, independent of the readers: TFRecord framing, tf.train.Example,
TensorProto (what ``tf.io.serialize_tensor`` writes) and the raw PNG + control_actions.txt layout."""

from __future__ import annotations

import struct
from pathlib import Path

import crc32c
import cv2
import numpy as np

# TensorFlow DataType enum values.
DT_FLOAT, DT_DOUBLE, DT_INT32, DT_UINT8, DT_STRING, DT_INT64 = 1, 2, 3, 4, 7, 9
_DT_OF = {np.dtype(np.float32): DT_FLOAT, np.dtype(np.float64): DT_DOUBLE, np.dtype(np.int32): DT_INT32,
          np.dtype(np.uint8): DT_UINT8, np.dtype(np.int64): DT_INT64}


def masked_crc(data: bytes) -> int:
    crc = crc32c.crc32c(data)
    return ((((crc >> 15) | (crc << 17)) & 0xFFFFFFFF) + 0xA282EAD8) & 0xFFFFFFFF


def frame_record(data: bytes) -> bytes:
    """One TFRecord: length, masked crc(length), data, masked crc(data)."""
    length = struct.pack("<Q", len(data))
    return length + struct.pack("<I", masked_crc(length)) + data + struct.pack("<I", masked_crc(data))


def varint(n: int) -> bytes:
    n &= (1 << 64) - 1
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def field_varint(field: int, n: int) -> bytes:
    return varint(field << 3) + varint(n)


def field_bytes(field: int, data: bytes) -> bytes:
    return varint(field << 3 | 2) + varint(len(data)) + data


def tensor_proto(array: np.ndarray | bytes | str, dtype: int | None = None, shape: tuple | None = None) -> bytes:
    """Serialize like tf.io.serialize_tensor: numeric -> tensor_content, str/bytes -> a scalar string_val."""
    if isinstance(array, (str, bytes)):
        value = array.encode() if isinstance(array, str) else array
        return field_varint(1, DT_STRING) + field_bytes(2, b"") + field_bytes(8, value)
    array = np.asarray(array)  # not ascontiguousarray: that turns a scalar into shape (1,)
    dims = b"".join(field_bytes(2, field_varint(1, d)) for d in (array.shape if shape is None else shape))
    code = _DT_OF[array.dtype] if dtype is None else dtype
    return field_varint(1, code) + field_bytes(2, dims) + field_bytes(4, array.astype(array.dtype.newbyteorder("<")).tobytes())


def example(features: dict[str, bytes | list[bytes]]) -> bytes:
    """A tf.train.Example whose features are all bytes_list."""
    entries = b""
    for key, values in features.items():
        values = [values] if isinstance(values, bytes) else values
        bytes_list = b"".join(field_bytes(1, v) for v in values)
        feature = field_bytes(1, bytes_list)
        entries += field_bytes(1, field_bytes(1, key.encode()) + field_bytes(2, feature))
    return field_bytes(1, entries)


def roam_example(frames_rgba: np.ndarray, actions: np.ndarray, folder_name: str) -> bytes:
    return example({"image_left": tensor_proto(frames_rgba), "action": tensor_proto(actions),
                    "folder_name": tensor_proto(folder_name)})


def write_tfrecord(path: Path, records: list[bytes]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"".join(frame_record(r) for r in records))
    return path


def random_sequence(rng: np.random.Generator, t: int, h: int = 8, w: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """RGBA uint8 [t,h,w,4] (opaque) and normalized float32 actions [t,1,2]."""
    frames = rng.integers(0, 256, size=(t, h, w, 4), dtype=np.uint8)
    frames[..., 3] = 255
    actions = rng.uniform(-1, 1, size=(t, 1, 2)).astype(np.float32)
    return frames, actions


def write_png(path: Path, rgb_or_rgba: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    code = cv2.COLOR_RGBA2BGRA if rgb_or_rgba.shape[-1] == 4 else cv2.COLOR_RGB2BGR
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb_or_rgba, code))
    assert ok
    path.write_bytes(buf.tobytes())
    return path


def write_raw_sequence(processed: Path, split: str, number: str, frames_rgba: np.ndarray,
                       lines: list[str], date: str = "date_2024_01_01", location: str = "lab") -> Path:
    """The raw layout for one sequence; returns its location folder."""
    loc = processed / split / date / location
    for t, frame in enumerate(frames_rgba, start=1):
        write_png(loc / f"Zed_{number}" / "left" / f"left{t:08d}.png", frame)
    rosbag = loc / f"Rosbag_{number}"
    rosbag.mkdir(parents=True, exist_ok=True)
    (rosbag / "control_actions.txt").write_text("".join(line + "\n" for line in lines))
    return loc
