"""The RoAM readers (TFRecord and raw) against the golden TensorFlow-written files, and on bad input."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from roam_writer import (
    example,
    random_sequence,
    roam_example,
    tensor_proto,
    write_png,
    write_raw_sequence,
    write_tfrecord,
)

from acvg_rl.data.episode import ROAM_ACTION_NORMALIZERS
from acvg_rl.data.errors import DataError
from acvg_rl.data.readers import (
    READERS,
    read_roam_raw,
    read_roam_raw_sequences,
    read_roam_tfrecord,
    read_roam_tfrecord_records,
)
from acvg_rl.data.readers.roam_tfrecord import ROAM_TIME_STEP

RAW_SEQ = Path("test/date_2022_06_04/lab")


def _manifest(roam_fixtures: Path) -> dict:
    return json.loads((roam_fixtures / "manifest.json").read_text())


def _expected(roam_fixtures: Path, seed: int):
    return np.load(roam_fixtures / f"expected_seed{seed}.npz")


@pytest.fixture
def raw_copy(roam_fixtures, tmp_path) -> Path:
    """A writable copy of the raw fixture's processed/ folder."""
    return Path(shutil.copytree(roam_fixtures / "raw" / "processed", tmp_path / "processed"))


@pytest.fixture
def tf_copy(roam_fixtures, tmp_path) -> Path:
    return Path(shutil.copytree(roam_fixtures / "tfrecord", tmp_path / "tfrecord"))


# --------------------------------------------------------------------------- golden files


def test_tfrecord_records_match_expected_exactly(roam_fixtures):
    for rel, seqs in _manifest(roam_fixtures)["files"].items():
        records = list(read_roam_tfrecord_records(roam_fixtures / "tfrecord" / rel))
        assert len(records) == len(seqs)
        for i, (rec, seq) in enumerate(zip(records, seqs)):
            exp = _expected(roam_fixtures, seq["seed"])
            assert rec["frames_rgba"].dtype == np.uint8 and rec["actions"].dtype == np.float32
            np.testing.assert_array_equal(rec["frames_rgba"], exp["frames"])
            np.testing.assert_array_equal(rec["actions"], exp["actions"])
            assert rec["folder_name"] == seq["folder_name"]
            assert rec["record"] == i and len(rec["frames_rgba"]) == seq["frames"]


def test_tfrecord_episodes(roam_fixtures):
    manifest = _manifest(roam_fixtures)
    episodes = list(read_roam_tfrecord(roam_fixtures / "tfrecord"))
    expected = [(rel, i, seq) for rel, seqs in manifest["files"].items() for i, seq in enumerate(seqs)]
    assert len(episodes) == len(expected) == 4
    assert len({e.episode_id for e in episodes}) == 4
    by_file = {(Path(e.extra["file"]).relative_to(roam_fixtures / "tfrecord").as_posix(), e.extra["record"]): e
               for e in episodes}
    for rel, i, seq in expected:
        ep = by_file[(rel, i)]
        exp = _expected(roam_fixtures, seq["seed"])
        np.testing.assert_array_equal(ep.frames, exp["frames"][..., :3])
        np.testing.assert_array_equal(ep.actions, exp["actions"][:, 0, :])
        assert ep.frames.flags.c_contiguous and ep.frames.flags.writeable
        assert ep.split == rel.split("_")[0]
        assert ep.extra["folder_name"] == seq["folder_name"]
        assert ep.source == "roam-tfrecord"
        assert ep.action_normalizers == ROAM_ACTION_NORMALIZERS == (0.1, 1.8)
        assert ep.time_step == pytest.approx(1 / 30)
        assert seq["folder_name"].endswith(ep.episode_id.split(":")[-1])
    assert [e.split for e in episodes] == ["train", "train", "train", "test"]


def test_raw_sequence_matches_seed3(roam_fixtures):
    exp = _expected(roam_fixtures, 3)
    (seq,) = read_roam_raw_sequences(roam_fixtures / "raw" / "processed")
    np.testing.assert_array_equal(seq["frames_rgba"], exp["frames"])
    # The raw file keeps one line per 3 frames: frames 0, 3, 6, ... carry the line's value (to float32
    # rounding of raw / normalizer) and the two frames after it hold it.
    lines = seq["action_lines"]
    assert lines.shape == (_manifest(roam_fixtures)["raw"]["action_lines"], 2)
    np.testing.assert_allclose(seq["actions"][::3], exp["actions"][::3, 0, :], rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(seq["actions"], np.repeat(seq["actions"][::3], 3, axis=0)[:24])
    np.testing.assert_allclose(seq["actions"][::3], lines / np.array([0.1, 1.8]), rtol=1e-6)
    assert seq["split"] == "test" and seq["sequence"] == (RAW_SEQ / "Zed_0003").as_posix()


def test_raw_episode_and_tfrecord_test_sequence_are_the_same_frames(roam_fixtures):
    (raw,) = read_roam_raw(roam_fixtures / "raw" / "processed")
    (tf_test,) = [e for e in read_roam_tfrecord(roam_fixtures / "tfrecord") if e.split == "test"]
    np.testing.assert_array_equal(raw.frames, tf_test.frames)
    assert raw.source == "roam-raw" and raw.split == "test"
    assert raw.action_normalizers == (0.1, 1.8) and raw.time_step == tf_test.time_step == ROAM_TIME_STEP
    assert tf_test.extra["folder_name"].endswith(raw.episode_id)


def test_readers_registry():
    assert READERS["roam-tfrecord"] is read_roam_tfrecord and READERS["roam-raw"] is read_roam_raw
    assert {"roam-tfrecord", "roam-raw", "npz", "png-csv"} <= set(READERS)


# --------------------------------------------------------------------------- TFRecord: shapes and layout


def test_tfrecord_multiple_records_and_any_image_size(tmp_path):
    rng = np.random.default_rng(0)
    seqs = [random_sequence(rng, 5, 32, 40), random_sequence(rng, 3, 32, 40), random_sequence(rng, 1, 7, 9)]
    write_tfrecord(tmp_path / "train_tfrecords" / "a.tfrecord",
                   [roam_example(f, a, f"/x/train/date_1/hall/Zed_{i:04d}") for i, (f, a) in enumerate(seqs[:2])])
    write_tfrecord(tmp_path / "train_tfrecords" / "b.tfrecord", [roam_example(*seqs[2], "/x/Zed_0009")])
    episodes = list(read_roam_tfrecord(tmp_path))  # no test_tfrecords/: fine
    assert [e.episode_id for e in episodes] == ["train/a#0:date_1/hall/Zed_0000", "train/a#1:date_1/hall/Zed_0001",
                                                "train/b#0:x/Zed_0009"]
    for ep, (frames, actions) in zip(episodes, seqs):
        np.testing.assert_array_equal(ep.frames, frames[..., :3])
        np.testing.assert_array_equal(ep.actions, actions[:, 0])


def test_tfrecord_root_without_split_folders(tmp_path):
    with pytest.raises(DataError, match="train_tfrecords/ and/or test_tfrecords/"):
        list(read_roam_tfrecord(tmp_path))


def test_tfrecord_split_folders_without_files(tmp_path):
    (tmp_path / "test_tfrecords").mkdir()
    with pytest.raises(DataError, match=r"no \*\.tfrecord files"):
        list(read_roam_tfrecord(tmp_path))


def _single(tmp_path: Path, record: bytes) -> Path:
    write_tfrecord(tmp_path / "test_tfrecords" / "bad.tfrecord", [record])
    return tmp_path


def _good(t: int = 4):
    return random_sequence(np.random.default_rng(1), t)


def test_tfrecord_image_wrong_dtype(tmp_path):
    frames, actions = _good()
    rec = roam_example(frames.astype(np.float32), actions, "/x/Zed_0001")
    with pytest.raises(DataError, match=r"bad\.tfrecord: record 0: feature 'image_left': expected uint8 \[T,H,W,4\] "
                                        r"RGBA frames, got float32"):
        list(read_roam_tfrecord(_single(tmp_path, rec)))


def test_tfrecord_image_wrong_rank(tmp_path):
    frames, actions = _good()
    rec = roam_example(frames[0], actions, "/x/Zed_0001")
    with pytest.raises(DataError, match=r"record 0: feature 'image_left': expected uint8 \[T,H,W,4\].*\[8, 10, 4\]"):
        list(read_roam_tfrecord(_single(tmp_path, rec)))


def test_tfrecord_action_wrong_dtype_and_shape(tmp_path):
    frames, actions = _good()
    for bad, got in ((actions.astype(np.float64), "float64"), (actions[:, 0], r"float32 \[4, 2\]")):
        with pytest.raises(DataError, match=rf"feature 'action': expected float32 \[T,1,2\].*{got}"):
            list(read_roam_tfrecord(_single(tmp_path, roam_example(frames, bad, "/x/Zed_0001"))))


def test_tfrecord_frames_and_actions_different_lengths(tmp_path):
    frames, actions = _good()
    rec = roam_example(frames, actions[:3], "/x/Zed_0001")
    with pytest.raises(DataError, match=r"bad\.tfrecord: record 0: 4 frames but 3 actions"):
        list(read_roam_tfrecord(_single(tmp_path, rec)))


def test_tfrecord_nan_action(tmp_path):
    frames, actions = _good()
    actions[2, 0, 1] = np.nan
    with pytest.raises(DataError, match=r"record 0: feature 'action': action at frame 2 is NaN"):
        list(read_roam_tfrecord(_single(tmp_path, roam_example(frames, actions, "/x/Zed_0001"))))


def test_tfrecord_missing_feature(tmp_path):
    frames, actions = _good()
    rec = example({"image_left": tensor_proto(frames), "folder_name": tensor_proto("/x")})
    with pytest.raises(DataError, match=r"record 0: feature 'action': missing feature 'action'"):
        list(read_roam_tfrecord(_single(tmp_path, rec)))


def test_tfrecord_folder_name_not_a_string(tmp_path):
    frames, actions = _good()
    rec = example({"image_left": tensor_proto(frames), "action": tensor_proto(actions),
                   "folder_name": tensor_proto(np.zeros(2, np.int32))})
    with pytest.raises(DataError, match=r"feature 'folder_name': expected one string"):
        list(read_roam_tfrecord(_single(tmp_path, rec)))


def test_tfrecord_corrupt_golden_copy_names_file_and_record(tf_copy):
    path = tf_copy / "train_tfrecords" / "roam_01.tfrecord"
    raw = bytearray(path.read_bytes())
    raw[-100] ^= 0xFF  # inside the second record's image bytes
    path.write_bytes(bytes(raw))
    with pytest.raises(DataError, match=r"roam_01\.tfrecord: record 1 at byte offset \d+: CRC mismatch in the \d+ data"):
        list(read_roam_tfrecord(tf_copy))


def test_tfrecord_truncated_golden_copy(tf_copy):
    path = tf_copy / "test_tfrecords" / "roam_00.tfrecord"
    path.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(DataError, match=r"roam_00\.tfrecord: record 0 at byte offset 0: truncated file"):
        list(read_roam_tfrecord(tf_copy))


# --------------------------------------------------------------------------- raw layout: bad input


def _left(raw_copy: Path) -> Path:
    return raw_copy / RAW_SEQ / "Zed_0003" / "left"


def _actions_file(raw_copy: Path) -> Path:
    return raw_copy / RAW_SEQ / "Rosbag_0003" / "control_actions.txt"


def test_raw_missing_frame(raw_copy):
    (_left(raw_copy) / "left00000005.png").unlink()
    with pytest.raises(DataError, match=r"left00000005\.png: missing frame 5; frames must be numbered 1\.\.23"):
        list(read_roam_raw(raw_copy))


def test_raw_unreadable_png(raw_copy):
    (_left(raw_copy) / "left00000007.png").write_bytes(b"not a png at all")
    with pytest.raises(DataError, match=r"left00000007\.png: not a readable PNG"):
        list(read_roam_raw(raw_copy))


def test_raw_truncated_png(raw_copy):
    png = _left(raw_copy) / "left00000002.png"
    png.write_bytes(png.read_bytes()[:200])
    with pytest.raises(DataError, match=r"left00000002\.png: not a readable PNG"):
        list(read_roam_raw(raw_copy))


def test_raw_malformed_action_line(raw_copy):
    path = _actions_file(raw_copy)
    lines = path.read_text().splitlines()
    lines[4] = "[0.01; -0.5]"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"control_actions\.txt: line 5: expected '\[v, w\]'"):
        list(read_roam_raw(raw_copy))


def test_raw_nan_action(raw_copy):
    path = _actions_file(raw_copy)
    lines = path.read_text().splitlines()
    lines[2] = "[nan, 0.5]"
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match=r"control_actions\.txt: line 3: action is NaN or infinite"):
        list(read_roam_raw(raw_copy))


def test_raw_action_overflowing_float32(raw_copy):
    path = _actions_file(raw_copy)
    lines = path.read_text().splitlines()
    lines[1] = "[1e300, 0.0]"
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match=r"control_actions\.txt: line 2: normalized action overflows float32"):
        list(read_roam_raw(raw_copy))


def test_raw_too_few_action_lines(raw_copy):
    path = _actions_file(raw_copy)
    path.write_text("\n".join(path.read_text().splitlines()[:7]) + "\n")
    with pytest.raises(DataError, match=r"7 action lines for the 24 frames .* expected at least 8"):
        list(read_roam_raw(raw_copy))


def test_raw_frames_of_different_sizes(raw_copy):
    write_png(_left(raw_copy) / "left00000010.png", np.zeros((40, 48, 4), np.uint8))
    with pytest.raises(DataError, match=r"left00000010\.png: frame of size 48x40 .* left00000001\.png is 48x48"):
        list(read_roam_raw(raw_copy))


def test_raw_missing_rosbag(raw_copy):
    shutil.rmtree(raw_copy / RAW_SEQ / "Rosbag_0003")
    with pytest.raises(DataError, match=r"Rosbag_0003/control_actions\.txt: missing"):
        list(read_roam_raw(raw_copy))


def test_raw_root_without_splits(tmp_path):
    (tmp_path / "processed").mkdir()
    with pytest.raises(DataError, match="did you mean its processed/ folder"):
        list(read_roam_raw(tmp_path))


def test_raw_written_sequence_any_size_and_step_held_actions(tmp_path):
    frames, _ = random_sequence(np.random.default_rng(2), 7, 32, 40)
    lines = ["[0.05, -0.9]", "[ 0.1 , 1.8 ]", "[-0.02,0.36]", "[0.0, 0.0]"]  # one spare line is allowed
    write_raw_sequence(tmp_path / "processed", "train", "0012", frames, lines)
    (ep,) = read_roam_raw(tmp_path / "processed")
    np.testing.assert_array_equal(ep.frames, frames[..., :3])
    want = np.array([[0.5, -0.5]] * 3 + [[1.0, 1.0]] * 3 + [[-0.2, 0.2]], np.float32)
    np.testing.assert_allclose(ep.actions, want, rtol=1e-6)
    assert ep.episode_id == "train/date_2024_01_01/lab/Zed_0012" and ep.split == "train"
