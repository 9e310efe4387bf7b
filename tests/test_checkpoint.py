"""Atomic checkpoints: hashes, fallback past a corrupted newest one, weights_only loading, pruning."""

import pickle

import pytest
import torch

from acvg_rl.training.checkpoint import (list_checkpoints, load_checkpoint_file, load_latest_checkpoint,
                                         save_checkpoint)


def test_roundtrip_and_pruning(tmp_path):
    for i in range(5):
        save_checkpoint(tmp_path, {"step": i, "w": torch.full((2,), float(i))}, keep=3)
    files = list_checkpoints(tmp_path)
    assert [p.name for p in files] == ["ckpt_00000002.pt", "ckpt_00000003.pt", "ckpt_00000004.pt"]
    state, path = load_latest_checkpoint(tmp_path)
    assert path == files[-1] and state["step"] == 4 and torch.equal(state["w"], torch.full((2,), 4.0))
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("damage", ["truncate", "flip", "no_hash"])
def test_corrupted_newest_falls_back_to_previous(tmp_path, damage):
    save_checkpoint(tmp_path, {"step": 1})
    newest = save_checkpoint(tmp_path, {"step": 2})
    data = newest.read_bytes()
    if damage == "truncate":
        newest.write_bytes(data[: len(data) // 2])
    elif damage == "flip":
        newest.write_bytes(data[:100] + bytes([data[100] ^ 0xFF]) + data[101:])
    else:
        newest.with_name(newest.name + ".sha256").unlink()
    with pytest.warns(UserWarning, match="skipping checkpoint"):
        state, path = load_latest_checkpoint(tmp_path)
    assert state["step"] == 1 and path.name == "ckpt_00000000.pt"


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("this must not run",))

    path = save_checkpoint(tmp_path, {"step": 0})
    import hashlib

    payload = pickle.dumps(Evil())
    # A torch.save file whose pickle holds an arbitrary callable: weights_only refuses it.
    import io

    buffer = io.BytesIO()
    torch.save({"x": Evil()}, buffer)
    path.write_bytes(buffer.getvalue())
    path.with_name(path.name + ".sha256").write_text(hashlib.sha256(buffer.getvalue()).hexdigest())
    with pytest.raises(ValueError, match="weights_only"):
        load_checkpoint_file(path)
    assert payload  # (the pickle itself is fine; loading it is what is refused)


def test_empty_directory(tmp_path):
    assert load_latest_checkpoint(tmp_path / "missing") is None
