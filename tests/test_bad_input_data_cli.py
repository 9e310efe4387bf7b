"""`python -m acvg_rl.data` on bad input: every case one `error:` line naming the file (and record, line
or option), exit status 1, no traceback, no hang, memory bounded by the input's size.

The inputs are written by the tests themselves (tests/roam_writer.py writes the RoAM formats without the
readers' code). Most runs call ``main`` in-process; the hang cases run the real CLI under a timeout.
"""

from __future__ import annotations

import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from roam_writer import (
    DT_FLOAT,
    DT_UINT8,
    example,
    field_bytes,
    field_varint,
    random_sequence,
    roam_example,
    tensor_proto,
    varint,
    write_png,
    write_tfrecord,
)

from acvg_rl.data.__main__ import main
from acvg_rl.data.errors import DataError
from acvg_rl.data.preprocess import clip_bounds, preprocess_episode
from acvg_rl.data.readers.tensor_proto import parse_tensor_proto


def cli_error(capsys, *argv) -> str:
    """Run the CLI, expect a one-line error; returns that line."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if not line.startswith("warning: ")]
    assert rc == 1, (out, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def build_error(capsys, fmt: str, src: Path, tmp_path: Path, *extra) -> str:
    out = tmp_path / "out"
    line = cli_error(capsys, "build", "--format", fmt, "--input", src, "--output", out, "--image-size", 16, *extra)
    assert not out.exists() and not (tmp_path / ".out.partial").exists(), "a failed build leaves nothing"
    return line


def write_npz(path: Path, t: int = 30, size: int = 16, m: int = 2, seed: int = 0, **extra) -> Path:
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, frames=rng.integers(0, 256, (t, size, size, 3), dtype=np.uint8),
             actions=rng.uniform(-1, 1, (t, m)).astype(np.float32), **extra)
    return path


@pytest.fixture
def npz_root(tmp_path) -> Path:
    root = tmp_path / "npz"
    write_npz(root / "train" / "a.npz")
    write_npz(root / "test" / "b.npz", seed=1)
    return root


# --------------------------------------------------------------------------- options


@pytest.mark.parametrize("flag,value", [
    ("--image-size", 0), ("--image-size", -8), ("--image-size", 100000), ("--frame-stride", 0),
    ("--frame-stride", -1), ("--clip-length", 0), ("--clip-length", -5), ("--clip-gap", -20),
    ("--train-window", 0), ("--train-window", 1), ("--test-window", -3), ("--num-train-frames", -1),
])
def test_bad_build_options_are_named(capsys, tmp_path, npz_root, flag, value):
    out = tmp_path / "out"
    args = ["build", "--format", "npz", "--input", npz_root, "--output", out, flag, value]
    if flag != "--image-size":
        args += ["--image-size", 16]
    line = cli_error(capsys, *args)
    assert flag in line and str(value) in line
    assert not out.exists()


def test_clip_options_that_never_advance_are_refused_directly():
    for length, gap in ((0, 0), (20, -20), (1, -1), (-1, 5)):
        with pytest.raises(DataError, match="clip_length"):
            clip_bounds(100, length, gap)


def test_a_stride_below_one_is_refused_directly():
    from acvg_rl.data.episode import Episode

    ep = Episode(np.zeros((10, 8, 8, 3), np.uint8), np.zeros((10, 2), np.float32), "synthetic", "e")
    for stride in (0, -1):
        with pytest.raises(DataError, match="frame_stride"):
            preprocess_episode(ep, 8, stride)


def test_the_real_cli_never_hangs_on_clip_options(tmp_path, npz_root):
    # each of these looped forever once (a clip that never advances): run the real CLI under a timeout
    script = ("import sys; from acvg_rl.data.__main__ import main; "
              "sys.exit(max(main(sys.argv[1:] + a) for a in "
              "[['--clip-length', '0', '--clip-gap', '0'], ['--clip-length', '20', '--clip-gap', '-20']]))")
    proc = subprocess.run([sys.executable, "-c", script, "build", "--format", "npz", "--input", str(npz_root),
                           "--output", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.count("error: ") == 2 and "Traceback" not in proc.stderr


# --------------------------------------------------------------------------- npz


@pytest.mark.parametrize("kwargs,expected", [
    (dict(t=0), "no frames"),
    (dict(size=0), "frames of size 0x0"),
    (dict(m=0), "actions of dimension 0"),
])
def test_empty_episodes_are_refused_naming_the_file(capsys, tmp_path, kwargs, expected):
    write_npz(tmp_path / "src" / "train" / "a.npz")
    write_npz(tmp_path / "src" / "train" / "bad.npz", **kwargs)
    line = build_error(capsys, "npz", tmp_path / "src", tmp_path)
    assert "bad.npz" in line and expected in line


def test_a_text_file_named_npz_is_not_called_pickled_data(capsys, tmp_path):
    (tmp_path / "src" / "train").mkdir(parents=True)
    (tmp_path / "src" / "train" / "notes.npz").write_text("just some text\n")
    line = build_error(capsys, "npz", tmp_path / "src", tmp_path)
    assert "notes.npz" in line and "not an .npz archive" in line and "pickle" not in line


def test_an_empty_npz_file_is_named(capsys, tmp_path):
    (tmp_path / "src" / "train").mkdir(parents=True)
    (tmp_path / "src" / "train" / "zero.npz").write_bytes(b"")
    assert "zero.npz" in build_error(capsys, "npz", tmp_path / "src", tmp_path)


@pytest.mark.parametrize("bad_first", [True, False])
def test_a_different_action_dimension_names_both_episodes(capsys, tmp_path, bad_first):
    names = ("a.npz", "b.npz") if bad_first else ("b.npz", "a.npz")
    write_npz(tmp_path / "src" / "train" / names[0], m=3)
    write_npz(tmp_path / "src" / "train" / names[1], m=2, seed=1)
    line = build_error(capsys, "npz", tmp_path / "src", tmp_path, "--train-window", 5)
    assert "a.npz" in line and "b.npz" in line and "action dimension" in line


def test_episodes_with_different_time_steps_are_not_merged(capsys, tmp_path):
    write_npz(tmp_path / "src" / "train" / "a.npz", time_step=0.1)
    write_npz(tmp_path / "src" / "train" / "b.npz", seed=1, time_step=0.2)
    line = build_error(capsys, "npz", tmp_path / "src", tmp_path, "--train-window", 5)
    assert "b.npz" in line and "a.npz" in line and "time step" in line


# --------------------------------------------------------------------------- png + csv


def _png_episode(folder: Path, numbers, rows: list[str]) -> None:
    rng = np.random.default_rng(0)
    for n in numbers:
        write_png(folder / f"frame_{n:04d}.png", rng.integers(0, 256, (8, 8, 3), dtype=np.uint8))
    (folder / "actions.csv").write_text("".join(r + "\n" for r in rows))


def test_a_gap_in_png_numbering_is_refused(capsys, tmp_path):
    numbers = [*range(1, 10), *range(11, 21)]  # frame 10 is missing
    _png_episode(tmp_path / "src" / "ep", numbers, ["0.1,0.2"] * len(numbers))
    line = build_error(capsys, "png-csv", tmp_path / "src", tmp_path, "--train-window", 5)
    assert "frame_0009.png" in line and "frame_0011.png" in line


@pytest.mark.parametrize("cell", ["1e39", "-3.5e38", "1e400"])
def test_a_csv_action_beyond_float32_names_file_and_line(capsys, tmp_path, cell):
    rows = ["v,w"] + ["0.1,0.2"] * 20
    rows[7] = f"0.1,{cell}"
    _png_episode(tmp_path / "src" / "ep", range(1, 21), rows)
    line = build_error(capsys, "png-csv", tmp_path / "src", tmp_path, "--train-window", 5)
    assert "actions.csv" in line and "line 8" in line


# --------------------------------------------------------------------------- RoAM TFRecord


def _roam_root(tmp_path: Path, records_by_file: dict[str, list[bytes]]) -> Path:
    root = tmp_path / "roam"
    for name, records in records_by_file.items():
        write_tfrecord(root / "train_tfrecords" / name, records)
    return root


def _good_record(t: int = 20, seed: int = 0) -> bytes:
    frames, actions = random_sequence(np.random.default_rng(seed), t)
    return roam_example(frames, actions, "processed/train/date_2024_01_01/lab/Zed_0001")


def _huge_frames_record(shape: tuple[int, ...]) -> bytes:
    """image_left declares `shape` but holds a single uint8 value (TensorFlow would repeat it)."""
    dims = b"".join(field_bytes(2, field_varint(1, d)) for d in shape)
    image = field_varint(1, DT_UINT8) + field_bytes(2, dims) + field_bytes(7, varint(7))
    _, actions = random_sequence(np.random.default_rng(0), shape[0] if shape[0] < 4096 else 1)
    return example({"image_left": image, "action": tensor_proto(actions), "folder_name": tensor_proto("x")})


@pytest.mark.parametrize("shape", [(1024, 256, 256, 4), (2**20, 2**16, 2**16, 4), (2**40, 2**10, 2**2, 192)])
def test_a_declared_size_larger_than_the_input_is_refused_before_allocating(capsys, tmp_path, shape):
    root = _roam_root(tmp_path, {"huge.tfrecord": [_huge_frames_record(shape)]})
    assert (root / "train_tfrecords" / "huge.tfrecord").stat().st_size < 16384
    tracemalloc.start()
    try:
        line = build_error(capsys, "roam-tfrecord", root, tmp_path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "huge.tfrecord" in line and "record 0" in line and "image_left" in line and "refusing" in line
    assert peak < 64 * 2**20, f"peak {peak / 2**20:.0f} MiB for a 16 KB input"


def test_tensor_proto_expansion_is_bounded_by_its_bytes():
    dims = field_bytes(2, field_bytes(2, field_varint(1, 10**6)))
    proto = field_varint(1, DT_FLOAT) + dims + field_bytes(5, struct.pack("<f", 0.5))
    with pytest.raises(DataError, match="refusing to expand"):
        parse_tensor_proto(proto)
    strings = field_varint(1, 7) + dims + field_bytes(8, b"ab")
    with pytest.raises(DataError, match="refusing to expand"):
        parse_tensor_proto(strings)


@pytest.mark.parametrize("shape", [(0, 8, 10, 4), (20, 0, 10, 4), (20, 8, 0, 4)])
def test_roam_frames_of_no_size_are_refused(capsys, tmp_path, shape):
    frames = np.zeros(shape, np.uint8)
    _, actions = random_sequence(np.random.default_rng(0), shape[0])
    root = _roam_root(tmp_path, {"empty.tfrecord": [roam_example(frames, actions, "x/Zed_0001")]})
    assert "empty.tfrecord" in build_error(capsys, "roam-tfrecord", root, tmp_path)


def test_an_empty_tfrecord_beside_good_ones_is_warned(capsys, tmp_path):
    root = _roam_root(tmp_path, {"a.tfrecord": [_good_record()], "b.tfrecord": []})
    capsys.readouterr()
    rc = main(["build", "--format", "roam-tfrecord", "--input", str(root), "--output", str(tmp_path / "out"),
               "--image-size", "16", "--train-window", "5"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert any("b.tfrecord" in line and "no records" in line for line in err.splitlines())


def test_only_empty_tfrecords_say_so(capsys, tmp_path):
    root = _roam_root(tmp_path, {"a.tfrecord": [], "b.tfrecord": []})
    line = build_error(capsys, "roam-tfrecord", root, tmp_path)
    assert "a.tfrecord" in line and "holds a record" in line and "long enough" not in line


# --------------------------------------------------------------------------- info


def test_info_on_a_folder_that_is_not_a_dataset(capsys, tmp_path):
    (tmp_path / "metadata.json").write_text('{"format_version": 1}')
    line = cli_error(capsys, "info", tmp_path)
    assert "metadata.json" in line and "missing key" in line
