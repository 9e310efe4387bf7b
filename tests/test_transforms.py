"""Replay-buffer transforms: frames <-> floats, flow maps, WindowToModelInputs and ActionNoise."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from acvg_rl.data.dataset import BuildOptions, build_dataset, load_storage, make_replay_buffer, sample_windows
from acvg_rl.data.episode import Episode
from acvg_rl.data.transforms import ActionNoise, WindowToModelInputs, float_to_frames, flow_maps, frames_to_float


def test_frames_to_float_range_and_round_trip():
    frames = torch.arange(256, dtype=torch.uint8).reshape(1, 1, 16, 16).expand(2, 3, 16, 16)
    x = frames_to_float(frames)
    assert x.dtype == torch.float32 and x.min() == -1 and x.max() == 1
    assert torch.equal(float_to_frames(x), frames)
    assert frames.dtype == torch.uint8  # the input is not modified
    assert torch.equal(float_to_frames(torch.tensor([-3.0, 3.0])), torch.tensor([0, 255], dtype=torch.uint8))


@pytest.mark.parametrize("time_dim", [0, 1, 2])
def test_flow_maps(time_dim):
    g = torch.Generator().manual_seed(0)
    frames = torch.rand(4, 5, 6, 3, generator=g)
    flow = flow_maps(frames, time_dim=time_dim)
    f, o = frames.movedim(time_dim, 0), flow.movedim(time_dim, 0)
    assert (o[0] == 0).all()
    for t in range(1, f.shape[0]):
        assert torch.equal(o[t], f[t] - f[t - 1])


def test_flow_of_a_single_frame_is_zero():
    assert (flow_maps(torch.ones(2, 1, 3, 4, 4)) == 0).all()


def _windows(b=3, length=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(frame=torch.randint(0, 256, (b, length, 3, 4, 4), generator=g, dtype=torch.uint8),
                      action=torch.randn(b, length, 2, generator=g), batch_size=[b, length])


def test_window_to_model_inputs_batched_and_flat_agree():
    windows = _windows()
    batched = WindowToModelInputs(5)(windows.clone())
    flat = WindowToModelInputs(5)(windows.clone().reshape(-1))
    assert flat.shape == (15,)
    assert (flat.reshape(3, 5) == batched).all()
    frame = frames_to_float(windows["frame"])
    assert torch.equal(batched["frame"], frame)
    assert (batched["flow"][:, 0] == 0).all()  # the first flow of every window, not only of the batch
    assert torch.equal(batched["flow"][:, 1:], frame[:, 1:] - frame[:, :-1])
    assert torch.equal(batched["action"], windows["action"])


def test_window_to_model_inputs_refuses_partial_windows():
    with pytest.raises(ValueError, match="not a whole number"):
        WindowToModelInputs(4)(_windows().reshape(-1))


# --------------------------------------------------------------------------- ActionNoise


def _actions(n=50_000, m=2, value=0.25):
    return TensorDict(action=torch.full((n, m), value), batch_size=[n])


@pytest.mark.parametrize("sigma", [0.05, 0.2, 1.0])
def test_action_noise_statistics(sigma):
    out = ActionNoise(sigma, seed=3)(_actions())
    noise = out["action"] - 0.25
    assert out["action"].dtype == torch.float32
    assert abs(noise.mean().item()) < 4 * sigma / noise.numel() ** 0.5
    assert noise.std().item() == pytest.approx(sigma, rel=0.02)
    assert abs(noise[:, 0].std().item() - noise[:, 1].std().item()) < 0.03 * sigma  # every dimension


def test_action_noise_is_seeded():
    a = ActionNoise(0.2, seed=7)(_actions(1000))["action"]
    b = ActionNoise(0.2, seed=7)(_actions(1000))["action"]
    c = ActionNoise(0.2, seed=8)(_actions(1000))["action"]
    assert torch.equal(a, b) and not torch.equal(a, c)
    torch.manual_seed(123)  # independent of the global RNG
    d = ActionNoise(0.2, seed=7)(_actions(1000))["action"]
    assert torch.equal(a, d)
    noise = ActionNoise(0.2, seed=7)
    first, second = noise(_actions(1000))["action"], noise(_actions(1000))["action"]
    assert not torch.equal(first, second)  # the stream goes on between batches


def test_action_noise_sigma_zero_unchanged():
    td = _actions(100)
    before = td["action"].clone()
    out = ActionNoise(0.0, seed=0)(td)
    assert torch.equal(out["action"], before)


def test_action_noise_leaves_other_keys_and_input_tensor_alone():
    td = _windows()
    frame, action = td["frame"].clone(), td["action"].clone()
    out = ActionNoise(0.2, seed=0)(td)
    assert torch.equal(out["frame"], frame)
    assert not torch.equal(out["action"], action)


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    rng = np.random.default_rng(0)
    eps = [Episode(frames=rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8),
                   actions=rng.uniform(-1, 1, (n, 2)).astype(np.float32), source="synthetic",
                   episode_id=f"ep{i}", split=split) for i, (n, split) in enumerate([(50, "train"), (50, "test")])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_dataset(eps, tmp_path_factory.mktemp("noise") / "ds", BuildOptions(image_size=8), progress=False)


def test_replay_buffer_action_noise_does_not_touch_the_storage(small_dataset):
    stored = load_storage(small_dataset, "train").get(slice(None))["action"].clone()
    torch.manual_seed(0)
    batch = sample_windows(make_replay_buffer(small_dataset, "train", batch_size=64, slice_len=15,
                                              action_noise=0.2, noise_seed=1))
    clean = stored[batch["t"]]  # one clip starting at t = 0: row index == t
    noise = batch["action"] - clean
    assert noise.std().item() == pytest.approx(0.2, rel=0.1)
    assert torch.equal(load_storage(small_dataset, "train").get(slice(None))["action"], stored)


def test_flow_maps_of_frames_that_need_gradients():
    frames = torch.rand(2, 4, 3, 5, 5, generator=torch.Generator().manual_seed(1), requires_grad=True)
    flow = flow_maps(frames)
    assert torch.equal(flow, flow_maps(frames.detach()))
    flow[:, 2].sum().backward()  # o_2 = x_2 - x_1
    assert (frames.grad[:, 2] == 1).all() and (frames.grad[:, 1] == -1).all() and (frames.grad[:, [0, 3]] == 0).all()
