"""The readers for users' own robots: one .npz per episode, or PNG frames plus actions.csv."""

from pathlib import Path

import cv2
import numpy as np
import pytest
from roam_writer import write_png

from acvg_rl.data.errors import DataError
from acvg_rl.data.readers import READERS, read_npz, read_png_csv


def _episode(rng: np.random.Generator, t: int = 5, m: int = 3, h: int = 6, w: int = 7):
    frames = rng.integers(0, 256, size=(t, h, w, 3), dtype=np.uint8)
    return frames, rng.uniform(-1, 1, size=(t, m)).astype(np.float32)


# --------------------------------------------------------------------------- npz


def test_npz_split_layout(tmp_path):
    rng = np.random.default_rng(0)
    a, b, c = _episode(rng), _episode(rng, t=2), _episode(rng, t=4)
    (tmp_path / "train").mkdir()
    (tmp_path / "test").mkdir()
    np.savez(tmp_path / "train" / "ep10.npz", frames=a[0], actions=a[1])
    np.savez_compressed(tmp_path / "train" / "ep2.npz", frames=b[0], actions=b[1], time_step=np.float64(0.05))
    np.savez(tmp_path / "test" / "run.npz", frames=c[0], actions=c[1], time_step=np.array([0.2]))
    eps = list(read_npz(tmp_path, action_normalizers=(1.0, 2.0, 3.0)))
    assert [(e.episode_id, e.split, e.time_step) for e in eps] == [
        ("train/ep2", "train", 0.05), ("train/ep10", "train", 0.1), ("test/run", "test", 0.2)]
    for ep, (frames, actions) in zip(eps, (b, a, c)):
        np.testing.assert_array_equal(ep.frames, frames)
        np.testing.assert_array_equal(ep.actions, actions)
        assert ep.source == "npz" and ep.action_normalizers == (1.0, 2.0, 3.0)
    assert READERS["npz"] is read_npz


def test_npz_flat_layout_is_train(tmp_path):
    frames, actions = _episode(np.random.default_rng(1))
    np.savez(tmp_path / "one.npz", frames=frames, actions=actions)
    (ep,) = read_npz(tmp_path)
    assert ep.split == "train" and ep.episode_id == "train/one" and ep.action_normalizers == ()


@pytest.mark.parametrize("change,message", [
    (lambda f, a: dict(frames=f.astype(np.float32), actions=a), r"'frames' must be uint8 \[T,H,W,3\] RGB, got float32"),
    (lambda f, a: dict(frames=f[0], actions=a), r"'frames' must be uint8 \[T,H,W,3\] RGB, got uint8 \[6, 7, 3\]"),
    (lambda f, a: dict(frames=f, actions=a.astype(np.float64)), r"'actions' must be float32 \[T,m\]"),
    (lambda f, a: dict(frames=f, actions=a[:, :, None]), r"'actions' must be float32 \[T,m\].*\[5, 3, 1\]"),
    (lambda f, a: dict(frames=f), r"missing key\(s\) \['actions'\]"),
    (lambda f, a: dict(frames=f, actions=a[:4]), "5 frames but 4 actions"),
    (lambda f, a: dict(frames=f, actions=np.where(np.arange(5)[:, None] == 3, np.inf, a).astype(np.float32)),
     r"action at frame 3 is NaN or infinite"),
    (lambda f, a: dict(frames=f, actions=a, time_step=np.array([0.1, 0.2])), "'time_step' must be one number"),
    (lambda f, a: dict(frames=f, actions=a, time_step=-1.0), "'time_step' must be positive"),
])
def test_npz_bad_file(tmp_path, change, message):
    np.savez(tmp_path / "bad.npz", **change(*_episode(np.random.default_rng(2))))
    with pytest.raises(DataError, match=rf"bad\.npz: {message}"):
        list(read_npz(tmp_path))


def test_npz_corrupt_archive(tmp_path):
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 garbage")
    with pytest.raises(DataError, match=r"bad\.npz: cannot read as \.npz"):
        list(read_npz(tmp_path))


def test_npz_wrong_normalizer_count(tmp_path):
    frames, actions = _episode(np.random.default_rng(3))
    np.savez(tmp_path / "a.npz", frames=frames, actions=actions)
    with pytest.raises(DataError, match=r"a\.npz: 2 action normalizers given for 3 action dimensions"):
        list(read_npz(tmp_path, action_normalizers=(1.0, 1.0)))


def test_npz_empty_and_mixed_layouts(tmp_path):
    with pytest.raises(DataError, match="no .npz episodes found"):
        list(read_npz(tmp_path))
    (tmp_path / "train").mkdir()
    frames, actions = _episode(np.random.default_rng(4))
    np.savez(tmp_path / "stray.npz", frames=frames, actions=actions)
    with pytest.raises(DataError, match=r"also \.npz files at the top \(stray\.npz"):
        list(read_npz(tmp_path))


# --------------------------------------------------------------------------- png + csv


def _write_png_csv(folder: Path, frames: np.ndarray, actions: np.ndarray, header: str | None = "v,w,z",
                   name: str = "frame_{}.png") -> Path:
    for t, frame in enumerate(frames, start=1):
        write_png(folder / name.format(t), frame)
    rows = ([header] if header else []) + [",".join(repr(float(x)) for x in row) for row in actions]
    (folder / "actions.csv").write_text("\n".join(rows) + "\n")
    return folder


def test_png_csv_split_layout_natural_order(tmp_path):
    rng = np.random.default_rng(5)
    a, b = _episode(rng, t=11), _episode(rng, t=2)
    _write_png_csv(tmp_path / "train" / "walk", *a)  # frame_1 .. frame_11: frame_10 must come after frame_9
    _write_png_csv(tmp_path / "test" / "turn", *b, header=None, name="{:04d}.png")
    eps = list(read_png_csv(tmp_path, time_step=0.05))
    assert [(e.episode_id, e.split) for e in eps] == [("train/walk", "train"), ("test/turn", "test")]
    for ep, (frames, actions) in zip(eps, (a, b)):
        np.testing.assert_array_equal(ep.frames, frames)
        np.testing.assert_array_equal(ep.actions, actions)
        assert ep.source == "png-csv" and ep.time_step == 0.05
    assert READERS["png-csv"] is read_png_csv


def test_png_csv_flat_layout_rgba_and_gray_frames(tmp_path):
    frames, actions = _episode(np.random.default_rng(6), t=2, m=1)
    ep_dir = tmp_path / "ep"
    write_png(ep_dir / "f1.png", np.concatenate([frames[0], np.full((6, 7, 1), 9, np.uint8)], axis=-1))
    ok = cv2.imwrite(str(ep_dir / "f2.png"), frames[1][..., 0])  # 8-bit gray
    assert ok
    (ep_dir / "actions.csv").write_text(f"{float(actions[0, 0])!r}\n{float(actions[1, 0])!r}\n")
    (ep,) = read_png_csv(tmp_path)
    assert ep.split == "train" and ep.episode_id == "train/ep"
    np.testing.assert_array_equal(ep.frames[0], frames[0])
    np.testing.assert_array_equal(ep.frames[1], np.repeat(frames[1][..., :1], 3, axis=-1))


def test_png_csv_row_count_mismatch(tmp_path):
    frames, actions = _episode(np.random.default_rng(7))
    _write_png_csv(tmp_path / "ep", frames, actions[:4])
    with pytest.raises(DataError, match=r"actions\.csv: 4 action rows for 5 PNG frames"):
        list(read_png_csv(tmp_path))


def test_png_csv_malformed_row(tmp_path):
    frames, actions = _episode(np.random.default_rng(8))
    path = _write_png_csv(tmp_path / "ep", frames, actions) / "actions.csv"
    lines = path.read_text().splitlines()
    lines[3] = "0.1,abc,0.2"
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match=r"actions\.csv: line 4: expected 3 numbers, got '0\.1,abc,0\.2'"):
        list(read_png_csv(tmp_path))


def test_png_csv_malformed_first_row_is_not_taken_for_a_header(tmp_path):
    frames, actions = _episode(np.random.default_rng(15))
    path = _write_png_csv(tmp_path / "ep", frames, actions, header=None) / "actions.csv"
    path.write_text("0.5,x,0.5\n" + path.read_text())
    with pytest.raises(DataError, match=r"actions\.csv: line 1: expected 3 numbers"):
        list(read_png_csv(tmp_path))


def test_png_csv_wrong_column_count(tmp_path):
    frames, actions = _episode(np.random.default_rng(9))
    path = _write_png_csv(tmp_path / "ep", frames, actions, header=None) / "actions.csv"
    lines = path.read_text().splitlines()
    lines[2] = "0.1,0.2"
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match=r"actions\.csv: line 3: expected 3 comma-separated values, got 2"):
        list(read_png_csv(tmp_path))


def test_png_csv_nan_action(tmp_path):
    frames, actions = _episode(np.random.default_rng(10))
    actions[1, 2] = np.nan
    _write_png_csv(tmp_path / "ep", frames, actions)
    with pytest.raises(DataError, match=r"actions\.csv: line 3: action is NaN or infinite"):
        list(read_png_csv(tmp_path))


def test_png_csv_unreadable_png(tmp_path):
    frames, actions = _episode(np.random.default_rng(11))
    (_write_png_csv(tmp_path / "ep", frames, actions) / "frame_3.png").write_bytes(b"\x89PNG broken")
    with pytest.raises(DataError, match=r"frame_3\.png: not a readable PNG"):
        list(read_png_csv(tmp_path))


def test_png_csv_missing_actions_and_missing_frames(tmp_path):
    frames, actions = _episode(np.random.default_rng(12))
    (_write_png_csv(tmp_path / "ep", frames, actions) / "actions.csv").unlink()
    with pytest.raises(DataError, match=r"ep/actions\.csv: missing"):
        list(read_png_csv(tmp_path))
    (tmp_path / "ep" / "actions.csv").write_text("1,2,3\n")
    for p in (tmp_path / "ep").glob("*.png"):
        p.unlink()
    with pytest.raises(DataError, match=r"ep: no \*\.png frames"):
        list(read_png_csv(tmp_path))


def test_png_csv_ambiguous_frame_numbers(tmp_path):
    frames, actions = _episode(np.random.default_rng(13), t=2)
    ep_dir = _write_png_csv(tmp_path / "ep", frames, actions)
    write_png(ep_dir / "frame_01.png", frames[0])
    with pytest.raises(DataError, match="frame_01.png and frame_1.png have the same number"):
        list(read_png_csv(tmp_path))


def test_png_csv_frames_of_different_sizes(tmp_path):
    frames, actions = _episode(np.random.default_rng(14), t=3)
    ep_dir = _write_png_csv(tmp_path / "ep", frames, actions)
    write_png(ep_dir / "frame_2.png", np.zeros((5, 7, 3), np.uint8))
    with pytest.raises(DataError, match=r"frame_2\.png: frame of size 7x5"):
        list(read_png_csv(tmp_path))


def test_png_csv_empty_root(tmp_path):
    with pytest.raises(DataError, match="no episode folders found"):
        list(read_png_csv(tmp_path))
