"""``tensorflow.TensorProto`` (what ``tf.io.serialize_tensor`` writes), decoded to numpy without TensorFlow.

The fields read (tensorflow/core/framework/tensor.proto)::

    TensorProto { DataType dtype = 1; TensorShapeProto tensor_shape = 2; bytes tensor_content = 4;
                  repeated float float_val = 5; repeated double double_val = 6; repeated int32 int_val = 7;
                  repeated bytes string_val = 8; repeated int64 int64_val = 10; repeated bool bool_val = 11;
                  repeated int32 half_val = 13; repeated uint32 uint32_val = 16; repeated uint64 uint64_val = 17; }
    TensorShapeProto { repeated Dim dim = 2; bool unknown_rank = 3; }   Dim { int64 size = 1; string name = 2; }

Numeric tensors are either ``tensor_content`` (raw little-endian bytes, exactly ``prod(shape) * itemsize``
of them) or the typed ``*_val`` field, where fewer values than elements repeat the last one (TensorFlow's
own rule for constants). String tensors use ``string_val`` and come back as an object array of ``bytes``.
"""

from __future__ import annotations

import math

import numpy as np

from acvg_rl.data.errors import DataError
from acvg_rl.data.readers.tfrecord import (
    WIRE_BYTES,
    WIRE_VARINT,
    Buffer,
    packed_fixed,
    packed_varints,
    proto_fields,
    to_signed64,
)

DT_STRING = 7

#: TensorFlow DataType enum -> (name, numpy dtype for tensor_content, the *_val field number).
_SUPPORTED: dict[int, tuple[str, np.dtype | None, int]] = {
    1: ("DT_FLOAT", np.dtype("<f4"), 5),
    2: ("DT_DOUBLE", np.dtype("<f8"), 6),
    3: ("DT_INT32", np.dtype("<i4"), 7),
    4: ("DT_UINT8", np.dtype("u1"), 7),
    5: ("DT_INT16", np.dtype("<i2"), 7),
    6: ("DT_INT8", np.dtype("i1"), 7),
    DT_STRING: ("DT_STRING", None, 8),
    9: ("DT_INT64", np.dtype("<i8"), 10),
    10: ("DT_BOOL", np.dtype("?"), 11),
    17: ("DT_UINT16", np.dtype("<u2"), 7),
    19: ("DT_HALF", np.dtype("<f2"), 13),
    22: ("DT_UINT32", np.dtype("<u4"), 16),
    23: ("DT_UINT64", np.dtype("<u8"), 17),
}
#: Known to TensorFlow but with no faithful numpy equivalent here; named in the error.
_UNSUPPORTED = {0: "DT_INVALID (dtype not set)", 8: "DT_COMPLEX64", 11: "DT_QINT8", 12: "DT_QUINT8",
                13: "DT_QINT32", 14: "DT_BFLOAT16", 15: "DT_QINT16", 16: "DT_QUINT16", 18: "DT_COMPLEX128",
                20: "DT_RESOURCE", 21: "DT_VARIANT"}


def dtype_name(code: int) -> str:
    """The TensorFlow name of a DataType enum value (for messages)."""
    if code in _SUPPORTED:
        return _SUPPORTED[code][0]
    return _UNSUPPORTED.get(code, f"unknown DataType {code}")


def _parse_shape(buf: memoryview, where: str, dims: list[int]) -> None:
    for field, wire, value in proto_fields(buf, where):
        if field == 3 and wire == WIRE_VARINT and value:
            raise DataError(f"{where}: tensor_shape has unknown rank; a stored tensor must have a known shape")
        if field != 2:
            continue
        if wire != WIRE_BYTES:
            raise DataError(f"{where}: tensor_shape.dim has protobuf wire type {wire}")
        size = 0
        for d_field, d_wire, d_value in proto_fields(value, where):
            if d_field == 1:
                if d_wire != WIRE_VARINT:
                    raise DataError(f"{where}: tensor_shape.dim.size has protobuf wire type {d_wire}")
                size = int(to_signed64([d_value])[0])
        if size < 0:
            raise DataError(f"{where}: tensor_shape has an unknown ({size}) dimension; a stored tensor must "
                            f"have a fully known shape")
        dims.append(size)


def _values_from_field(code: int, entries: list, where: str) -> np.ndarray:
    """The typed *_val field of a numeric dtype as a flat array of that dtype."""
    name, dt, _ = _SUPPORTED[code]
    if code == 1:
        return packed_fixed(entries, "<f4", where, "float_val")
    if code == 2:
        return packed_fixed(entries, "<f8", where, "double_val")
    raw = packed_varints(entries, where, name.lower())
    if code == 19:  # half_val holds the IEEE binary16 bit patterns in int32s
        return np.array(raw, dtype=np.uint64).astype(np.uint16).view(np.float16)
    if code in (22, 23):
        return np.array(raw, dtype=np.uint64).astype(dt)
    if code == 10:
        return np.array(raw, dtype=np.uint64) != 0
    # int_val / int64_val: sign-extend, then narrow like TensorFlow (which stores uint8 etc. in int32s).
    return to_signed64(raw).astype(dt)


def parse_tensor_proto(data: Buffer, where: str = "TensorProto", *, copy: bool = True) -> np.ndarray:
    """Decode a serialized ``TensorProto`` into a numpy array of its dtype and shape.

    Refuses unknown or unsupported dtypes, unknown shapes, and ``tensor_content`` whose size is not
    ``prod(shape) * itemsize``. String tensors come back as an object array of ``bytes``.
    ``copy=False`` returns a read-only view into ``data`` where possible (no second copy of big images).
    ``where`` prefixes error messages.
    """
    code = 0
    dims: list[int] = []
    content: memoryview | None = None
    vals: dict[int, list] = {}
    for field, wire, value in proto_fields(data, where):
        if field == 1:
            if wire != WIRE_VARINT:
                raise DataError(f"{where}: dtype has protobuf wire type {wire}")
            code = value
        elif field == 2:
            if wire != WIRE_BYTES:
                raise DataError(f"{where}: tensor_shape has protobuf wire type {wire}")
            _parse_shape(value, where, dims)  # repeated occurrences merge, as protobuf does
        elif field == 4:
            if wire != WIRE_BYTES:
                raise DataError(f"{where}: tensor_content has protobuf wire type {wire}")
            content = value
        else:
            vals.setdefault(field, []).append((wire, value))
    if code not in _SUPPORTED:
        raise DataError(f"{where}: unsupported tensor dtype {dtype_name(code)}; supported: "
                        f"{', '.join(n for n, _, _ in _SUPPORTED.values())}")
    name, dt, val_field = _SUPPORTED[code]
    shape = tuple(dims)
    n = math.prod(shape)
    entries = vals.get(val_field, [])

    if code == DT_STRING:
        if content is not None and len(content):
            raise DataError(f"{where}: DT_STRING tensor with tensor_content; expected string_val")
        strings = []
        for wire, value in entries:
            if wire != WIRE_BYTES:
                raise DataError(f"{where}: string_val has protobuf wire type {wire}")
            strings.append(bytes(value))
        _check_expansion(len(strings), n, 8, len(data), where, name, shape)
        values = _fill(strings, n, where, name)
        out = np.empty(n, dtype=object)
        out[:] = values
        return out.reshape(shape)

    if content is not None and len(content):
        expected = n * dt.itemsize
        if len(content) != expected:
            raise DataError(f"{where}: {name} tensor of shape {list(shape)} needs {expected} bytes of "
                            f"tensor_content, got {len(content)}")
        arr = np.frombuffer(content, dtype=dt).reshape(shape)
        # Native byte order for callers; a copy only happens on big-endian machines.
        arr = arr.astype(dt.newbyteorder("="), copy=False)
        return arr.copy() if copy else arr
    values = _values_from_field(code, entries, where)
    _check_expansion(len(values), n, dt.itemsize, len(data), where, name, shape)
    return _fill(values, n, where, name).astype(dt.newbyteorder("="), copy=False).reshape(shape)


def _check_expansion(count: int, n: int, itemsize: int, input_bytes: int, where: str, name: str,
                     shape: tuple) -> None:
    """Refuse, before any allocation, a tensor whose few values would be repeated into more bytes than
    the serialized tensor itself holds: memory stays bounded by the input's size."""
    if 0 < count < n and n * itemsize > input_bytes:  # none at all: _fill's own message
        raise DataError(f"{where}: {name} tensor declares shape {list(shape)} ({n * itemsize} bytes) but holds "
                        f"only {count} value(s) in {input_bytes} bytes; refusing to expand it")


def _fill(values, n: int, where: str, name: str):
    """Apply TensorFlow's rule: fewer values than elements repeat the last value; none is an error."""
    count = len(values)
    if count == n:
        return values
    if count > n:
        raise DataError(f"{where}: {name} tensor of {n} elements holds {count} values")
    if count == 0:
        raise DataError(f"{where}: {name} tensor of {n} elements has no content (no tensor_content and no values)")
    if isinstance(values, np.ndarray):
        return np.concatenate([values, np.repeat(values[-1:], n - count)])
    return list(values) + [values[-1]] * (n - count)
