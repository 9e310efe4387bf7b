"""TFRecord framing, tf.train.Example and TensorProto decoding, on the golden files and on hand-made bytes."""

import json
import struct
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from roam_writer import (
    field_bytes,
    field_varint,
    frame_record,
    masked_crc,
    tensor_proto,
    varint,
    write_tfrecord,
)

from acvg_rl.data.errors import DataError
from acvg_rl.data.readers import iter_tfrecord, parse_example, parse_tensor_proto


def _two_records(tmp_path: Path) -> Path:
    return write_tfrecord(tmp_path / "two.tfrecord", [b"first record", b"second, longer record"])


def test_fixture_record_counts_match_manifest(roam_fixtures):
    manifest = json.loads((roam_fixtures / "manifest.json").read_text())
    for rel, seqs in manifest["files"].items():
        records = list(iter_tfrecord(roam_fixtures / "tfrecord" / rel))
        assert len(records) == len(seqs)


def test_fixture_example_and_tensors(roam_fixtures):
    data = next(iter_tfrecord(roam_fixtures / "tfrecord/test_tfrecords/roam_00.tfrecord"))
    ex = parse_example(data)
    assert set(ex) == {"image_left", "action", "folder_name"}
    assert all(isinstance(v, list) and len(v) == 1 and isinstance(v[0], bytes) for v in ex.values())
    expected = np.load(roam_fixtures / "expected_seed3.npz")
    frames = parse_tensor_proto(ex["image_left"][0])
    assert frames.dtype == np.uint8 and frames.flags.writeable
    np.testing.assert_array_equal(frames, expected["frames"])
    np.testing.assert_array_equal(parse_tensor_proto(ex["action"][0]), expected["actions"])
    name = parse_tensor_proto(ex["folder_name"][0])
    assert name.shape == () and name.item() == b"/home/robot/roam/processed/test/date_2022_06_04/lab/Zed_0003"


def test_roundtrip_records_and_empty_file(tmp_path):
    assert list(iter_tfrecord(_two_records(tmp_path))) == [b"first record", b"second, longer record"]
    assert list(iter_tfrecord(write_tfrecord(tmp_path / "empty.tfrecord", []))) == []
    assert list(iter_tfrecord(write_tfrecord(tmp_path / "zero.tfrecord", [b""]))) == [b""]


def test_data_crc_mismatch(tmp_path):
    path = _two_records(tmp_path)
    raw = bytearray(path.read_bytes())
    second = len(frame_record(b"first record"))
    raw[second + 12 + 3] ^= 0x01  # one bit of the second record's data
    path.write_bytes(bytes(raw))
    records = iter_tfrecord(path)
    assert next(records) == b"first record"
    with pytest.raises(DataError, match=rf"two\.tfrecord: record 1 at byte offset {second}: CRC mismatch in the 21 data"):
        next(records)


def test_length_crc_mismatch(tmp_path):
    path = _two_records(tmp_path)
    raw = bytearray(path.read_bytes())
    raw[0] ^= 0x01  # the first record's length, its CRC left as it was
    path.write_bytes(bytes(raw))
    with pytest.raises(DataError, match=r"two\.tfrecord: record 0 at byte offset 0: CRC mismatch in the length"):
        list(iter_tfrecord(path))


def test_truncated_mid_record(tmp_path):
    path = _two_records(tmp_path)
    raw = path.read_bytes()
    path.write_bytes(raw[:-10])  # cut inside the second record's data
    second = len(frame_record(b"first record"))
    with pytest.raises(DataError, match=rf"two\.tfrecord: record 1 at byte offset {second}: truncated file"):
        list(iter_tfrecord(path))


def test_truncated_mid_header(tmp_path):
    path = _two_records(tmp_path)
    second = len(frame_record(b"first record"))
    path.write_bytes(path.read_bytes()[:second + 5])
    with pytest.raises(DataError, match=rf"record 1 at byte offset {second}: truncated file: 5 of the 12 header"):
        list(iter_tfrecord(path))


def test_huge_length_is_refused_before_allocating(tmp_path):
    length = struct.pack("<Q", 2**62)
    path = tmp_path / "huge.tfrecord"
    path.write_bytes(length + struct.pack("<I", masked_crc(length)) + b"tiny")  # a valid length CRC
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(DataError, match=r"huge\.tfrecord: record 0 at byte offset 0: truncated file: the record "
                                            r"says 4611686018427387904 data bytes"):
            list(iter_tfrecord(path))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - start < 0.5
    assert peak < 1 << 20


def test_huge_length_with_stale_crc_is_a_crc_error(tmp_path):
    path = _two_records(tmp_path)
    raw = bytearray(path.read_bytes())
    raw[:8] = struct.pack("<Q", 2**62)
    path.write_bytes(bytes(raw))
    with pytest.raises(DataError, match="CRC mismatch in the length"):
        list(iter_tfrecord(path))


def test_missing_file_is_a_data_error(tmp_path):
    with pytest.raises(DataError, match=r"nope\.tfrecord: cannot open"):
        list(iter_tfrecord(tmp_path / "nope.tfrecord"))


def test_example_float_and_int64_lists_packed_and_unpacked():
    packed_floats = field_bytes(2, field_bytes(1, np.array([1.5, -2.0], "<f4").tobytes()))
    unpacked_floats = field_bytes(2, varint(1 << 3 | 5) + struct.pack("<f", 3.25))
    packed_ints = field_bytes(3, field_bytes(1, varint(7) + varint(-3)))
    unpacked_ints = field_bytes(3, field_varint(1, 2**40))

    def entry(key, feature):
        return field_bytes(1, field_bytes(1, key.encode()) + field_bytes(2, feature))

    ex = field_bytes(1, entry("f", packed_floats) + entry("g", unpacked_floats) + entry("i", packed_ints)
                     + entry("j", unpacked_ints) + entry("empty", b""))
    out = parse_example(ex)
    np.testing.assert_array_equal(out["f"], np.array([1.5, -2.0], np.float32))
    assert out["f"].dtype == np.float32
    np.testing.assert_array_equal(out["g"], [3.25])
    np.testing.assert_array_equal(out["i"], [7, -3])
    assert out["i"].dtype == np.int64
    np.testing.assert_array_equal(out["j"], [2**40])
    assert out["empty"] == []


def test_example_field_past_end_of_message():
    bad = varint(1 << 3 | 2) + varint(100) + b"short"
    with pytest.raises(DataError, match="rec 7: protobuf field 1 at byte 0 claims 100 bytes but only 5 remain"):
        parse_example(bad, "rec 7")


def test_example_truncated_varint():
    with pytest.raises(DataError, match="truncated protobuf varint"):
        parse_example(b"\x0a\xff")


def test_tensor_proto_numeric_dtypes_roundtrip():
    for arr in (np.arange(6, dtype=np.float32).reshape(2, 3), np.arange(4, dtype=np.float64),
                np.array([[-5, 7]], dtype=np.int32), np.array([-1, 2**40], dtype=np.int64),
                np.zeros((0, 3), dtype=np.uint8), np.array(3.5, dtype=np.float32)):
        out = parse_tensor_proto(tensor_proto(arr))
        assert out.dtype == arr.dtype and out.shape == arr.shape
        np.testing.assert_array_equal(out, arr)


def test_tensor_proto_typed_values_repeat_the_last_like_tensorflow():
    dims = field_bytes(2, field_bytes(2, field_varint(1, 3)))
    proto = field_varint(1, 1) + dims + field_bytes(5, struct.pack("<f", 0.5))
    np.testing.assert_array_equal(parse_tensor_proto(proto), np.full(3, 0.5, np.float32))
    ints = field_varint(1, 4) + dims + field_bytes(7, varint(1) + varint(2) + varint(255))
    out = parse_tensor_proto(ints)
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, [1, 2, 255])


def test_tensor_proto_string_vector():
    dims = field_bytes(2, field_bytes(2, field_varint(1, 2)))
    proto = field_varint(1, 7) + dims + field_bytes(8, b"ab") + field_bytes(8, b"")
    out = parse_tensor_proto(proto)
    assert out.dtype == object and out.tolist() == [b"ab", b""]


@pytest.mark.parametrize("code,name", [(14, "DT_BFLOAT16"), (21, "DT_VARIANT"), (99, "unknown DataType 99"),
                                       (0, "DT_INVALID")])
def test_tensor_proto_unsupported_dtype(code, name):
    proto = tensor_proto(np.zeros(2, np.uint8), dtype=code)
    with pytest.raises(DataError, match=f"img: unsupported tensor dtype {name}"):
        parse_tensor_proto(proto, "img")


def test_tensor_proto_wrong_content_size():
    proto = tensor_proto(np.zeros(5, np.float32), shape=(2, 3))
    with pytest.raises(DataError, match=r"DT_FLOAT tensor of shape \[2, 3\] needs 24 bytes of tensor_content, got 20"):
        parse_tensor_proto(proto)


def test_tensor_proto_unknown_dimension():
    proto = tensor_proto(np.zeros(2, np.float32), shape=(-1,))
    with pytest.raises(DataError, match="unknown .*-1.* dimension"):
        parse_tensor_proto(proto)


def test_tensor_proto_without_content():
    proto = field_varint(1, 1) + field_bytes(2, field_bytes(2, field_varint(1, 4)))
    with pytest.raises(DataError, match="DT_FLOAT tensor of 4 elements has no content"):
        parse_tensor_proto(proto)
