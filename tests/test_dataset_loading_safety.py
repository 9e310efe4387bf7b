"""A built dataset folder is untrusted input: loading it never unpickles, never writes, and checks every
file against metadata.json; a build replaces only a folder that verifiably is a dataset, file by file."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import NonTensorData, TensorDict

from acvg_rl.data.__main__ import main
from acvg_rl.data.dataset import (
    METADATA_FILE,
    BuildOptions,
    build_dataset,
    iter_windows,
    load_storage,
    make_replay_buffer,
    read_metadata,
    verify_dataset,
)
from acvg_rl.data.episode import Episode
from acvg_rl.data.errors import DataError
from acvg_rl.data.storage_files import FIELD_DTYPES


def _episodes(n_train: int = 2, n_test: int = 1, length: int = 20):
    rng = np.random.default_rng(0)
    for i in range(n_train + n_test):
        yield Episode(rng.integers(0, 256, (length, 16, 16, 3), dtype=np.uint8),
                      rng.uniform(-1, 1, (length, 2)).astype(np.float32), "synthetic", f"ep{i}",
                      "train" if i < n_train else "test")


def _build(out: Path, **kw) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_dataset(_episodes(), out, BuildOptions(image_size=16, train_window=5, test_window=5),
                             progress=False, **kw)


@pytest.fixture
def built(tmp_path) -> Path:
    return _build(tmp_path / "ds")


def _info_error(capsys, root: Path) -> str:
    capsys.readouterr()
    assert main(["info", str(root)]) == 1
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


def _every_loader_refuses(root: Path, match: str) -> None:
    for load in (lambda: load_storage(root, "train"), lambda: make_replay_buffer(root, "train", slice_len=5),
                 lambda: verify_dataset(root)):
        with pytest.raises(DataError, match=match):
            load()


def _snapshot(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- no code from a dataset folder


def test_a_pickled_field_is_refused_and_never_runs(built, tmp_path, capsys):
    sentinel = tmp_path / "the_pickle_ran"
    train = built / "train"
    storage_meta = (train / "storage_metadata.json").read_bytes()
    rows = TensorDict.load_memmap(train).clone()  # into memory, so the folder can be rewritten
    rows["note"] = NonTensorData(_Touch(sentinel), batch_size=rows.batch_size)
    shutil.rmtree(train)
    rows.memmap_(train)  # tensordict writes the object as train/note/*.pickle, listed in meta.json
    (train / "storage_metadata.json").write_bytes(storage_meta)
    assert list((train / "note").glob("*.pickle"))

    err = _info_error(capsys, built)
    assert "note" in err
    _every_loader_refuses(built, "note")
    with pytest.raises(DataError, match="note"):
        _build(built, overwrite=True)  # not a dataset this tool wrote: not replaced either
    assert not sentinel.exists(), "a dataset folder ran code"
    # the check is what protects: torchrl's own loader (allow_pickle=True) runs it
    TensorDict.load_memmap(train, allow_pickle=True)
    assert sentinel.exists()


class _Touch:
    """Unpickles into a call that creates a file: the stand-in for arbitrary code."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return pathlib.Path.touch, (pathlib.Path(self.path),)


def test_an_unknown_field_in_meta_json_is_refused(built, capsys):
    meta_path = built / "train" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["extra"] = {"type": "NonTensorData"}
    meta_path.write_text(json.dumps(meta))
    assert "'extra'" in _info_error(capsys, built)
    _every_loader_refuses(built, "extra")


@pytest.mark.parametrize("name", ["obj", "note.pickle", "frame.memmap.bak"])
def test_a_stray_entry_in_a_split_folder_is_refused(built, capsys, name):
    (built / "train" / name).mkdir() if "." not in name else (built / "train" / name).write_bytes(b"x")
    assert name in _info_error(capsys, built)
    _every_loader_refuses(built, name)


def test_a_symlinked_storage_file_is_refused(built, tmp_path):
    frame = built / "train" / "frame.memmap"
    elsewhere = tmp_path / "elsewhere.memmap"
    shutil.move(frame, elsewhere)
    frame.symlink_to(elsewhere)
    _every_loader_refuses(built, "frame.memmap")


# --------------------------------------------------------------------------- sizes, dtypes and counts


@pytest.mark.parametrize("field", list(FIELD_DTYPES))
@pytest.mark.parametrize("change", ["truncate", "extend", "delete"])
def test_a_storage_file_of_the_wrong_size_is_refused_and_left_as_it_is(built, capsys, field, change):
    path = built / "train" / f"{field}.memmap"
    data = path.read_bytes()
    if change == "delete":
        path.unlink()
    else:
        path.write_bytes(data[: len(data) // 2] if change == "truncate" else data + b"\0" * 8)
    before = _snapshot(built)
    assert f"{field}.memmap" in _info_error(capsys, built)
    _every_loader_refuses(built, f"{field}.memmap")
    assert _snapshot(built) == before, "loading changed the files on disk"


def test_a_wrong_dtype_or_shape_in_meta_json_is_refused(built):
    meta_path = built / "train" / "meta.json"
    original = meta_path.read_text()
    for key, value in (("dtype", "torch.float64"), ("shape", [40, 3, 8, 8]), ("is_nested", True)):
        meta = json.loads(original)
        meta["frame"][key] = value
        meta_path.write_text(json.dumps(meta))
        _every_loader_refuses(built, "'frame'")


@pytest.mark.parametrize("edit", [
    lambda m: m["splits"]["train"].update(frames=m["splits"]["train"]["frames"] - 1),
    lambda m: m.update(image_size=[32, 32]),
    lambda m: m.update(action_dim=3),
    lambda m: m["splits"]["train"].update(clips=m["splits"]["train"]["clips"] + 1),
])
def test_metadata_counts_that_disagree_with_the_storage_are_refused(built, capsys, edit):
    meta = json.loads((built / METADATA_FILE).read_text())
    edit(meta)
    # keep the totals consistent, so that it is the storage check that refuses
    for total, part in (("num_frames", "frames"), ("num_clips", "clips"), ("num_episodes", "episodes")):
        meta[total] = sum(meta["splits"][s][part] for s in ("train", "test"))
    (built / METADATA_FILE).write_text(json.dumps(meta))
    _info_error(capsys, built)
    _every_loader_refuses(built, "train")


def test_metadata_totals_that_disagree_with_the_splits_are_refused(built):
    meta = json.loads((built / METADATA_FILE).read_text())
    meta["num_frames"] += 1
    (built / METADATA_FILE).write_text(json.dumps(meta))
    with pytest.raises(DataError, match="num_frames"):
        read_metadata(built)


def test_every_missing_metadata_key_is_named(built, capsys):
    original = json.loads((built / METADATA_FILE).read_text())
    for key in sorted(set(original) - {"format_version"}):
        meta = {k: v for k, v in original.items() if k != key}
        (built / METADATA_FILE).write_text(json.dumps(meta))
        assert f"missing key {key!r}" in _info_error(capsys, built), key


@pytest.mark.parametrize("key,value", [("num_frames", -1), ("num_frames", "60"), ("image_size", [16]),
                                       ("action_dim", 0), ("splits", {"train": {}}), ("time_step", None)])
def test_metadata_values_of_the_wrong_type_are_named(built, capsys, key, value):
    meta = json.loads((built / METADATA_FILE).read_text())
    meta[key] = value
    (built / METADATA_FILE).write_text(json.dumps(meta))
    assert repr(key) in _info_error(capsys, built)


def test_a_loaded_storage_never_writes_to_disk(built):
    before = _snapshot(built)
    storage = load_storage(built, "train")
    storage._storage["frame"][0] = 0  # copy-on-write: stays in this process
    storage._storage["action"][:] = 7.0
    list(iter_windows(built, "test", window=5, batch_size=2))
    assert _snapshot(built) == before
    assert not torch.equal(load_storage(built, "train").get(slice(None))["action"],
                           torch.full_like(storage._storage["action"], 7.0))


# --------------------------------------------------------------------------- nothing deleted that a build did not write


def test_stray_metadata_and_a_photo_are_not_a_dataset(built, tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    shutil.copy(built / METADATA_FILE, mine / METADATA_FILE)
    (mine / "photo.jpg").write_bytes(b"\xff\xd8 precious")
    info_reason = _info_error(capsys, mine)[len("error: "):].strip()
    for overwrite in (False, True):
        with pytest.raises(DataError) as e:
            _build(mine, overwrite=overwrite)
        message = str(e.value)
        assert "not a dataset folder" in message and info_reason in message, "build and info must agree"
        assert "overwrite" not in message
    assert (mine / "photo.jpg").read_bytes() == b"\xff\xd8 precious"


def test_a_dataset_with_a_file_added_is_not_replaced(built, capsys):
    (built / "notes.txt").write_text("mine")
    (built / "train" / "plot.png").write_bytes(b"mine")
    with pytest.raises(DataError, match="not a dataset folder"):
        _build(built, overwrite=True)
    assert (built / "notes.txt").read_text() == "mine" and (built / "train" / "plot.png").read_bytes() == b"mine"


def test_overwrite_replaces_a_verified_dataset(built):
    with pytest.raises(DataError, match="overwrite"):
        _build(built)
    _build(built, overwrite=True)
    assert len(load_storage(built, "train")) == 40


def test_a_partial_folder_the_tool_did_not_leave_is_kept(tmp_path):
    partial = tmp_path / ".ds.partial"
    partial.mkdir()
    (partial / "thesis.tex").write_text("mine")
    with pytest.raises(DataError, match="not what an interrupted build leaves"):
        _build(tmp_path / "ds")
    assert (partial / "thesis.tex").read_text() == "mine"


@pytest.mark.parametrize("output", [".", "..", "./"])
def test_the_current_folder_or_its_parent_is_never_an_output(tmp_path, monkeypatch, capsys, output):
    work = tmp_path / "a" / "work"
    work.mkdir(parents=True)
    (work / "keep.txt").write_text("mine")
    src = tmp_path / "src" / "train"
    src.mkdir(parents=True)
    rng = np.random.default_rng(0)
    np.savez(src / "e.npz", frames=rng.integers(0, 256, (30, 16, 16, 3), dtype=np.uint8),
             actions=np.zeros((30, 2), np.float32))
    monkeypatch.chdir(work)
    capsys.readouterr()
    rc = main(["build", "--format", "npz", "--input", str(src.parent), "--output", output, "--image-size", "16"])
    err = capsys.readouterr().err
    assert rc == 1 and "current folder" in err and err.count("\n") == 1
    assert (work / "keep.txt").read_text() == "mine" and sorted(os.listdir(work)) == ["keep.txt"]
    assert sorted(os.listdir(tmp_path / "a")) == ["work"]
