"""Preprocessing, dataset build/load, window sampling and interrupted builds (acvg_rl.data.dataset)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import MemoryMappedTensor

import acvg_rl.data.dataset as dataset_mod
from acvg_rl.data.dataset import (
    action_autoregression,
    METADATA_FILE,
    BuildOptions,
    action_statistics,
    build_dataset,
    iter_windows,
    load_storage,
    make_replay_buffer,
    read_metadata,
    sample_windows,
)
from acvg_rl.data.episode import Episode
from acvg_rl.data.errors import DataError
from acvg_rl.data.preprocess import clip_bounds, preprocess_episode, resize_frames
from acvg_rl.data.transforms import WindowToModelInputs, frames_to_float


def make_episode(i: int, length: int, split: str = "train", *, size: int = 16, action_dim: int = 2,
                 seed: int | None = None, time_step: float = 0.1) -> Episode:
    rng = np.random.default_rng(1000 + i if seed is None else seed)
    return Episode(frames=rng.integers(0, 256, (length, size, size, 3), dtype=np.uint8),
                   actions=rng.uniform(-1, 1, (length, action_dim)).astype(np.float32),
                   source="synthetic", episode_id=f"ep{i}", split=split, time_step=time_step)


def build_quiet(episodes, output, options=BuildOptions(image_size=16), **kw) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_dataset(episodes, output, options, progress=False, **kw)


# --------------------------------------------------------------------------- preprocess


@pytest.mark.parametrize("shape", [(40, 80), (80, 40), (41, 70), (12, 20)])
def test_resize_centre_crops_non_square_frames(shape):
    h, w = shape
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    frame = np.zeros((h, w, 3), np.uint8)
    frame[...] = (0, 0, 255)  # blue outside the centre square
    frame[top:top + side, left:left + side] = (200, 30, 10)
    out = resize_frames(np.stack([frame, frame]), 16)  # shrinking (INTER_AREA) and, for 12x20, growing
    assert out.shape == (2, 16, 16, 3) and out.dtype == np.uint8
    assert (out == np.array([200, 30, 10], np.uint8)).all(), "border pixels leaked in: not a centre crop"


def test_resize_keeps_the_crop_unstretched():
    # A square of side 40 in the centre of a 40x80 frame, left half red, right half green: after the crop
    # and resize the split is in the middle (a stretch of the full frame would put green at 3/4 of it).
    frame = np.zeros((40, 80, 3), np.uint8)
    frame[:, 20:40] = (255, 0, 0)
    frame[:, 40:60] = (0, 255, 0)
    out = resize_frames(frame[None], 8)[0]
    assert (out[:, :4] == (255, 0, 0)).all() and (out[:, 4:] == (0, 255, 0)).all()


def test_resize_same_size_is_unchanged():
    frames = np.random.default_rng(0).integers(0, 256, (3, 16, 16, 3), dtype=np.uint8)
    np.testing.assert_array_equal(resize_frames(frames, 16), frames)


@pytest.mark.parametrize("length,clip_length,gap,min_length,expected", [
    (110, 50, 10, 1, [(0, 50), (60, 110)]),
    (55, 50, 10, 1, [(0, 50)]),                       # the gap swallows the tail
    (130, 50, 10, 15, [(0, 50), (60, 110)]),          # a 10-frame tail (120..130) is dropped ...
    (130, 50, 10, 10, [(0, 50), (60, 110), (120, 130)]),  # ... or kept at min_length 10
    (125, 50, 10, 5, [(0, 50), (60, 110), (120, 125)]),
    (30, 50, 10, 25, [(0, 30)]),                      # one short clip, long enough
    (24, 50, 10, 25, []),                             # too short for one window
    (0, 50, 10, 1, []),
    (30, 20, 5, 10, [(0, 20)]),                       # tail 25..30 (5 frames) < 10
])
def test_clip_bounds(length, clip_length, gap, min_length, expected):
    assert clip_bounds(length, clip_length, gap, min_length) == expected


@pytest.mark.parametrize("stride", [1, 2, 3])
def test_frame_stride_subsamples_and_scales_time_step(stride):
    ep = make_episode(0, 10, time_step=0.1)
    out = preprocess_episode(ep, 16, stride)
    assert len(out) == len(range(0, 10, stride))
    np.testing.assert_array_equal(out.frames, ep.frames[::stride])
    np.testing.assert_array_equal(out.actions, ep.actions[::stride])
    assert out.time_step == pytest.approx(0.1 * stride)
    assert (out.episode_id, out.split, out.source) == (ep.episode_id, ep.split, ep.source)


# --------------------------------------------------------------------------- build and load

# ep0: 120 frames -> clips (0,50), (60,110); tail 120.. empty. ep1: 30 -> (0,30). ep2: 10 -> skipped (< 15).
# ep3 (test): 50 -> (0,50). ep4 (test): 40 -> (0,40). ep5 (test): 20 -> skipped (< 25).
EPISODES = [(0, 120, "train"), (1, 30, "train"), (2, 10, "train"), (3, 50, "test"), (4, 40, "test"), (5, 20, "test")]


def _episodes():
    return [make_episode(i, n, split) for i, n, split in EPISODES]


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    return build_quiet(_episodes(), tmp_path_factory.mktemp("built") / "ds")


def test_metadata_counts(built):
    meta = read_metadata(built)
    assert meta["splits"] == {"train": {"frames": 50 + 50 + 30, "clips": 3, "episodes": 2},
                              "test": {"frames": 50 + 40, "clips": 2, "episodes": 2}}
    assert (meta["num_episodes"], meta["num_frames"], meta["num_clips"]) == (4, 220, 5)
    assert meta["skipped_episodes"] == ["ep2", "ep5"]
    assert meta["image_size"] == [16, 16] and meta["action_dim"] == 2
    assert meta["source"] == "synthetic" and meta["time_step"] == pytest.approx(0.1)


def test_stored_frames_and_actions_equal_the_input_exactly(built):
    episodes = {i: e for i, e in enumerate(_episodes())}
    expected_clips = {"train": [(0, 0, 50), (0, 60, 110), (1, 0, 30)], "test": [(3, 0, 50), (4, 0, 40)]}
    for split, clips in expected_clips.items():
        rows = load_storage(built, split).get(slice(None))
        assert rows["frame"].dtype == torch.uint8 and rows["action"].dtype == torch.float32
        assert rows["frame"].shape[1:] == (3, 16, 16)
        cursor = 0
        for ep_index, start, stop in clips:
            ep = episodes[ep_index]
            part = rows[cursor:cursor + stop - start]
            np.testing.assert_array_equal(part["frame"].numpy(), ep.frames[start:stop].transpose(0, 3, 1, 2))
            np.testing.assert_array_equal(part["action"].numpy(), ep.actions[start:stop])
            assert (part["episode"] == ep_index).all()
            assert part["t"].tolist() == list(range(start, stop))
            assert len(set(part["clip"].tolist())) == 1
            cursor += stop - start
        assert cursor == len(rows)
    train_clips = load_storage(built, "train").get(slice(None))["clip"].unique().tolist()
    test_clips = load_storage(built, "test").get(slice(None))["clip"].unique().tolist()
    assert not set(train_clips) & set(test_clips), "clip ids must be global"


def test_stored_frames_are_the_resized_frames(tmp_path, roam_fixtures):
    from acvg_rl.data.readers import read_roam_tfrecord

    out = build_quiet(read_roam_tfrecord(roam_fixtures / "tfrecord"), tmp_path / "ds", BuildOptions(image_size=32))
    expected = np.load(roam_fixtures / "expected_seed0.npz")["frames"][..., :3]
    rows = load_storage(out, "train").get(slice(None))
    first = rows[rows["episode"] == 0]
    np.testing.assert_array_equal(first["frame"].numpy(), resize_frames(expected, 32).transpose(0, 3, 1, 2))


def test_load_storage_is_memory_mapped(built):
    storage = load_storage(built, "train")
    for key in ("frame", "action", "clip", "t"):
        tensor = storage._storage[key]
        assert isinstance(tensor, MemoryMappedTensor), key
        assert Path(tensor.filename).resolve().parent == (built / "train").resolve()


def test_slice_sampler_windows_never_cross_a_clip(built):
    torch.manual_seed(0)
    buffer = make_replay_buffer(built, "train", batch_size=8, slice_len=15)
    storage = load_storage(built, "train")
    stored = storage.get(slice(None))
    clip_ranges = {}
    for c in stored["clip"].unique().tolist():
        ts = stored["t"][stored["clip"] == c]
        clip_ranges[c] = (int(ts.min()), int(ts.max()))
    starts = set()
    for _ in range(60):
        batch = sample_windows(buffer)
        assert batch.shape == (8, 15)
        clip, t = batch["clip"], batch["t"]
        assert (clip == clip[:, :1]).all(), "a window spans two clips"
        assert (t.diff(dim=1) == 1).all(), "a window is not consecutive frames"
        for c, first, last in zip(clip[:, 0].tolist(), t[:, 0].tolist(), t[:, -1].tolist()):
            lo, hi = clip_ranges[c]
            assert lo <= first and last <= hi
            starts.add((c, first))
        # the sampled rows are the stored rows they claim to be
        rows = storage.get(batch["index"].reshape(-1))
        torch.testing.assert_close(batch["frame"].flatten(0, 1), frames_to_float(rows["frame"]), rtol=0, atol=0)
        torch.testing.assert_close(batch["action"].flatten(0, 1), rows["action"], rtol=0, atol=0)
    # the sampler does reach the last window of the short clip (30 frames: starts 0..15) and of the others
    assert {c for c, _ in starts} == set(clip_ranges)
    assert any(first == clip_ranges[c][1] - 14 for c, first in starts)


def test_sampler_draws_the_windows_a_traj_key_slice_sampler_draws(built):
    # make_replay_buffer's WindowSampler finds the clips once; SliceSampler looking them up in the storage by
    # traj_key at every sample must draw the very same windows from the same seed (the trainer's draws kept)
    from torchrl.data import SliceSampler, TensorDictReplayBuffer

    ours = make_replay_buffer(built, "train", batch_size=8, slice_len=15, model_inputs=False)
    lookup = TensorDictReplayBuffer(
        storage=load_storage(built, "train"), batch_size=8 * 15,
        sampler=SliceSampler(slice_len=15, traj_key="clip", strict_length=True, truncated_key=None))
    for seed in range(5):
        torch.manual_seed(seed)
        a = ours.sample()
        torch.manual_seed(seed)
        b = lookup.sample()
        assert torch.equal(a["index"], b["index"])
        assert torch.equal(a["frame"], b["frame"])


def test_action_autoregression_recovers_a_known_predictor_and_never_fits_across_clips(tmp_path):
    # a_{t+1} = A1 a_{t-1} + A2 a_t + b + noise within every episode; each episode starts from an unrelated
    # random action, so a fit over runs that cross a clip boundary differs from the right one
    rng = np.random.default_rng(0)
    a1, a2, b = np.array([[0.2, 0.0], [0.1, -0.3]]), np.array([[0.5, 0.1], [0.0, 0.6]]), np.array([0.05, -0.02])
    episodes = []
    for i in range(8):
        ep = make_episode(i, 60)
        acts = np.zeros((60, 2))
        acts[:2] = rng.uniform(-3, 3, (2, 2))
        for t in range(2, 60):
            acts[t] = a1 @ acts[t - 2] + a2 @ acts[t - 1] + b + rng.normal(0, 0.1, 2)
        episodes.append(Episode(ep.frames, acts.astype(np.float32), source=ep.source, episode_id=ep.episode_id,
                                split="train", time_step=ep.time_step))
    episodes.append(make_episode(9, 40, "test"))
    out = build_quiet(episodes, tmp_path / "ds", BuildOptions(image_size=16, clip_length=30, clip_gap=0))
    storage = load_storage(out, "train")
    weight, bias = action_autoregression(storage, 2)
    assert weight.shape == (2, 4) and bias.shape == (2,)

    actions, clips = storage._storage["action"].numpy().astype(np.float64), storage._storage["clip"].numpy()
    assert len(np.unique(clips)) == 16

    def fit(rows):  # reference: numpy least squares over the given target rows
        x = np.stack([np.concatenate([actions[t - 2], actions[t - 1], [1.0]]) for t in rows])
        sol = np.linalg.lstsq(x, actions[rows], rcond=None)[0]
        return sol[:-1].T, sol[-1]

    within = [t for t in range(2, len(actions)) if clips[t] == clips[t - 1] == clips[t - 2]]
    ref_w, ref_b = fit(within)
    np.testing.assert_allclose(weight.numpy(), ref_w, atol=1e-5)
    np.testing.assert_allclose(bias.numpy(), ref_b, atol=1e-5)
    np.testing.assert_allclose(weight.numpy(), np.concatenate([a1, a2], 1), atol=0.1)  # close to the truth
    across_w, _ = fit(list(range(2, len(actions))))  # what ignoring the clips would give
    assert np.abs(across_w - ref_w).max() > 1e-3
    with pytest.raises(ValueError, match="order"):
        action_autoregression(storage, 0)


def test_sampled_flows(built):
    torch.manual_seed(1)
    batch = sample_windows(make_replay_buffer(built, "train", batch_size=4, slice_len=15))
    frame, flow = batch["frame"], batch["flow"]
    assert frame.dtype == torch.float32 and frame.min() >= -1 and frame.max() <= 1
    assert (flow[:, 0] == 0).all()
    assert torch.equal(flow[:, 1:], frame[:, 1:] - frame[:, :-1])
    assert flow[:, 1:].abs().sum() > 0


def test_row_storage_gathers_what_tensordict_indexing_gathers(built):
    storage = load_storage(built, "train")
    rows = storage._storage  # the memory-mapped TensorDict
    index = torch.tensor([5, 0, 5, len(storage) - 1, 17])
    for given in (index, index.numpy(), (index,)):
        got = storage.get(given)
        assert got.batch_size == torch.Size([5]) and set(got.keys()) == set(rows.keys())
        for key in rows.keys():
            assert not isinstance(got[key], MemoryMappedTensor), key  # fresh tensors, not views of the map
            assert torch.equal(got[key], rows[key][index]), key
    assert torch.equal(storage.get(slice(2, 4))["frame"], rows["frame"][2:4])  # other indices: TensorStorage's path
    got["frame"].zero_()  # a gathered batch is the caller's: writing to it leaves the files alone
    assert rows["frame"][index].any()


def test_action_statistics_of_a_split(built):
    storage = load_storage(built, "train")
    actions = storage.get(slice(None))["action"].double()
    mean, std = action_statistics(storage)
    torch.testing.assert_close(mean, actions.mean(0).float())
    torch.testing.assert_close(std, actions.std(0).float())
    assert mean.shape == (actions.shape[1],)


def test_uint8_samples_become_the_same_model_inputs(built):
    torch.manual_seed(3)
    raw = sample_windows(make_replay_buffer(built, "train", batch_size=4, slice_len=15, model_inputs=False))
    torch.manual_seed(3)
    ready = sample_windows(make_replay_buffer(built, "train", batch_size=4, slice_len=15))
    assert raw["frame"].dtype == torch.uint8 and "flow" not in raw.keys()
    converted = WindowToModelInputs(15)(raw.clone())
    assert torch.equal(converted["frame"], ready["frame"]) and torch.equal(converted["flow"], ready["flow"])


def test_iter_windows_deterministic_and_non_overlapping(built):
    # test clips: 50 frames (starts 0, 25) and 40 frames (start 0; 15 left over)
    batches = list(iter_windows(built, "test", window=25, batch_size=2))
    again = list(iter_windows(built, "test", window=25, batch_size=2))
    assert [b.shape for b in batches] == [torch.Size([2, 25]), torch.Size([1, 25])]
    for a, b in zip(batches, again):
        assert (a == b).all()
    windows = torch.cat(batches)
    assert [(int(w["episode"][0]), int(w["t"][0])) for w in windows] == [(3, 0), (3, 25), (4, 0)]
    seen = set()
    for w in windows:
        assert (w["clip"] == w["clip"][0]).all() and (w["t"].diff() == 1).all()
        rows = {(int(c), int(t)) for c, t in zip(w["clip"], w["t"])}
        assert not rows & seen, "windows overlap"
        seen |= rows
        assert (w["flow"][0] == 0).all() and torch.equal(w["flow"][1:], w["frame"][1:] - w["frame"][:-1])
    assert len(list(iter_windows(built, "test", window=25, batch_size=8, max_windows=2))[0]) == 2
    assert [b.shape for b in iter_windows(built, "test", window=40, batch_size=8)] == [torch.Size([2, 40])]


def test_short_sequences_skipped_with_a_warning(tmp_path):
    with pytest.warns(UserWarning) as record:
        build_dataset([make_episode(0, 30), make_episode(1, 14), make_episode(2, 30, "test"),
                       make_episode(3, 24, "test")], tmp_path / "ds", BuildOptions(image_size=16), progress=False)
    messages = [str(w.message) for w in record]
    assert any("'ep1'" in m and "14 frames" in m for m in messages)
    assert any("'ep3'" in m and "24 frames" in m for m in messages)
    assert not any("'ep0'" in m or "'ep2'" in m for m in messages)
    assert read_metadata(tmp_path / "ds")["skipped_episodes"] == ["ep1", "ep3"]


def test_no_window_left_is_an_error(tmp_path):
    with pytest.warns(UserWarning) as record, pytest.raises(DataError, match="no episode is long enough"):
        build_dataset([make_episode(0, 14), make_episode(1, 24, "test")], tmp_path / "ds",
                      BuildOptions(image_size=16), progress=False)
    assert ["'ep0'" in str(w.message) for w in record] == [True, False]
    assert ["'ep1'" in str(w.message) for w in record] == [False, True]
    assert not (tmp_path / "ds").exists()
    assert not (tmp_path / ".ds.partial").exists()


def test_mixed_action_dims_refused(tmp_path):
    episodes = [make_episode(0, 20, action_dim=2), make_episode(1, 20, action_dim=3)]
    with pytest.raises(DataError, match="'ep1'.*action dimension 3"):
        build_quiet(episodes, tmp_path / "ds")
    with pytest.raises(DataError):
        read_metadata(tmp_path / "ds")


def test_empty_split_loads_as_an_error(tmp_path):
    out = build_quiet([make_episode(0, 20)], tmp_path / "ds")
    assert read_metadata(out)["splits"]["test"] == {"frames": 0, "clips": 0, "episodes": 0}
    with pytest.raises(DataError, match="test split is empty"):
        load_storage(out, "test")


def test_existing_dataset_needs_overwrite(tmp_path):
    out = build_quiet([make_episode(0, 20)], tmp_path / "ds")
    with pytest.raises(DataError, match="overwrite"):
        build_quiet([make_episode(1, 30)], out)
    assert read_metadata(out)["num_frames"] == 20
    build_quiet([make_episode(1, 30)], out, overwrite=True)
    assert read_metadata(out)["num_frames"] == 30


def test_build_never_replaces_a_folder_that_is_not_a_dataset(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("precious")
    for overwrite in (False, True):
        with pytest.raises(DataError, match="not a dataset folder"):
            build_quiet([make_episode(0, 20)], folder, overwrite=overwrite)
        assert (folder / "notes.txt").read_text() == "precious"
    (tmp_path / "empty").mkdir()  # an empty folder is fine
    assert read_metadata(build_quiet([make_episode(0, 20)], tmp_path / "empty"))["num_frames"] == 20


def test_read_metadata_rejects_non_datasets(tmp_path):
    with pytest.raises(DataError, match="metadata.json is missing"):
        read_metadata(tmp_path)
    (tmp_path / METADATA_FILE).write_text("{not json")
    with pytest.raises(DataError, match="not valid JSON"):
        read_metadata(tmp_path)
    (tmp_path / METADATA_FILE).write_text("[]")
    with pytest.raises(DataError, match="JSON object"):
        read_metadata(tmp_path)
    (tmp_path / METADATA_FILE).write_text(json.dumps({"format_version": 999}))
    with pytest.raises(DataError, match="format_version"):
        read_metadata(tmp_path)


# --------------------------------------------------------------------------- interrupted builds


def _interrupted(episodes, at: int):
    for i, ep in enumerate(episodes):
        if i == at:
            raise KeyboardInterrupt
        yield ep


def _complete(out: Path) -> None:
    meta = read_metadata(out)
    assert meta["num_episodes"] == 3 and meta["num_frames"] == 20 + 30 + 25
    assert len(load_storage(out, "train")) == 50 and len(load_storage(out, "test")) == 25


def _three():
    return [make_episode(0, 20), make_episode(1, 30), make_episode(2, 25, "test")]


def test_interrupt_while_reading_episodes_then_rebuild(tmp_path):
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        build_quiet(_interrupted(_three(), at=2), out)
    with pytest.raises(DataError, match="interrupted build"):
        read_metadata(out)
    build_quiet(_three(), out)
    _complete(out)
    assert not (tmp_path / ".ds.partial").exists()


def test_interrupt_after_metadata_before_rename_then_rebuild(tmp_path, monkeypatch):
    # the worst moment: everything written into the partial folder, not yet renamed into place
    real = dataset_mod._fsync_write

    def write_then_die(path, text):
        real(path, text)
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset_mod, "_fsync_write", write_then_die)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        build_quiet(_three(), out)
    with pytest.raises(DataError):
        read_metadata(out)
    monkeypatch.setattr(dataset_mod, "_fsync_write", real)
    build_quiet(_three(), out)
    _complete(out)


def test_two_builds_of_one_folder_at_once_wait_for_each_other(tmp_path):
    # Two jobs started together (a sweep) both find no dataset and build it. Before the lock, the second
    # took the first's live partial folder for a killed build and removed it under the first's feet.
    import threading

    out, inside, release = tmp_path / "ds", threading.Event(), threading.Event()

    def first_episodes():
        for i, ep in enumerate(_three()):
            if i == 1:  # mid-build, partial folder on disk, lock held
                inside.set()
                assert release.wait(10)
            yield ep

    read_by_second = []

    def second_episodes():
        for ep in _three():
            read_by_second.append(ep)
            yield ep

    errors, second_done = [], threading.Event()

    def run(episodes, done=None):
        try:
            build_quiet(episodes, out, exist_ok=True)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)
        if done is not None:
            done.set()

    first = threading.Thread(target=run, args=(first_episodes(),))
    first.start()
    assert inside.wait(10)
    second = threading.Thread(target=run, args=(second_episodes(), second_done))
    second.start()
    assert not second_done.wait(0.3), "the second build did not wait for the first"
    assert (tmp_path / ".ds.partial").is_dir()  # the first's partial folder is still there
    release.set()
    first.join(10)
    second.join(10)
    assert not errors, errors
    _complete(out)
    assert read_by_second == []  # it found the first's dataset and built nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no lock or partial folder left
    # without exist_ok a second build of a complete dataset is still refused
    with pytest.raises(DataError, match="already there"):
        build_quiet(_three(), out)


def test_interrupted_overwrite_keeps_the_old_dataset(tmp_path):
    out = build_quiet([make_episode(9, 40)], tmp_path / "ds")
    with pytest.raises(KeyboardInterrupt):
        build_quiet(_interrupted(_three(), at=1), out, overwrite=True)
    assert read_metadata(out)["num_frames"] == 40
    assert len(load_storage(out, "train")) == 40
    build_quiet(_three(), out, overwrite=True)
    _complete(out)


KILLED_BUILD = textwrap.dedent("""
    import time
    from pathlib import Path
    import numpy as np
    from acvg_rl.data.dataset import BuildOptions, build_dataset
    from acvg_rl.data.episode import Episode

    def slow():
        for i, (n, split) in enumerate([(20, "train"), (30, "train"), (25, "test")]):
            if i == 2:
                Path({ready!r}).write_text("ready")  # episodes 0 and 1 are in the partial folder
                time.sleep(600)
            rng = np.random.default_rng(i)
            yield Episode(frames=rng.integers(0, 256, (n, 16, 16, 3), dtype=np.uint8),
                          actions=np.zeros((n, 2), np.float32), source="synthetic", episode_id=f"ep{{i}}",
                          split=split)

    build_dataset(slow(), Path({out!r}), BuildOptions(image_size=16), progress=False)
""")


def test_sigkill_during_build_then_rebuild(tmp_path):
    out, ready = tmp_path / "ds", tmp_path / "ready"
    script = KILLED_BUILD.format(ready=str(ready), out=str(out))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not ready.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the build never got going"
            time.sleep(0.05)
        assert list((tmp_path / ".ds.partial" / "chunks").glob("train_*.npz"))
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    with pytest.raises(DataError, match="interrupted build"):
        read_metadata(out)
    build_quiet(_three(), out)
    _complete(out)
    assert not (tmp_path / ".ds.partial").exists()


def test_iter_windows_stride_takes_every_other_frame_of_the_same_dataset(built):
    # test clips: 50 frames and 40 frames; stride 2, 10 frames span 19 rows: starts 0, 19 (50) and 0, 19 (40)
    windows = torch.cat(list(iter_windows(built, "test", window=10, batch_size=8, stride=2)))
    assert windows.shape == torch.Size([4, 10])
    assert [(int(w["episode"][0]), int(w["t"][0])) for w in windows] == [(3, 0), (3, 19), (4, 0), (4, 19)]
    for w in windows:
        assert (w["clip"] == w["clip"][0]).all() and (w["t"].diff() == 2).all()
        assert torch.equal(w["flow"][1:], w["frame"][1:] - w["frame"][:-1]) and (w["flow"][0] == 0).all()
    dense = next(iter_windows(built, "test", window=19, batch_size=1))[0]
    assert torch.equal(windows[0]["frame"], dense["frame"][::2]) and torch.equal(windows[0]["action"], dense["action"][::2])
    with pytest.raises(ValueError, match="stride"):
        next(iter_windows(built, "test", window=10, stride=0))


def test_action_autoregression_with_too_few_runs_in_a_clip_says_so(built):
    # 29 past actions: the clips of 50, 50 and 30 frames hold 21 + 21 + 1 runs, fewer than 59 coefficients
    with pytest.raises(DataError, match="too few to fit"):
        action_autoregression(load_storage(built, "train"), 29)


def test_reusing_a_dataset_built_with_other_options_warns_with_both_values(built):
    from omegaconf import OmegaConf

    from acvg_rl.training.setup import prepare_dataset

    data_cfg = OmegaConf.create({"format": "built", "dataset_dir": str(built)})
    same = BuildOptions(**read_metadata(built)["options"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the options it was built with: no warning
        assert prepare_dataset(data_cfg, same) == built
    other = BuildOptions(**{**read_metadata(built)["options"], "train_window": same.train_window + 10})
    with pytest.warns(UserWarning, match=rf"train_window={same.train_window + 10} \(built with {same.train_window}\)"):
        assert prepare_dataset(data_cfg, other) == built
