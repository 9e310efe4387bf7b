"""WindowSampler: SliceSampler's windows, drawn without its per-call bookkeeping."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

from acvg_rl.data.window_sampler import WindowSampler

# clips of unequal length, one too short for a 10-row window (2), one exactly as long (3)
CLIP = torch.tensor([0] * 23 + [1] * 40 + [2] * 7 + [3] * 10 + [4] * 31)


def buffer_with(sampler, clip: torch.Tensor = CLIP, generator: torch.Generator | None = None) -> TensorDictReplayBuffer:
    rows = TensorDict(clip=clip, row=torch.arange(len(clip)), batch_size=[len(clip)])
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(len(clip)), sampler=sampler, batch_size=6 * 10,
                                    generator=generator)
    buffer.extend(rows)
    return buffer


def test_draws_the_windows_slice_sampler_draws_over_unequal_clips():
    ours = buffer_with(WindowSampler(CLIP, 10))
    reference = buffer_with(SliceSampler(slice_len=10, traj_key="clip", strict_length=True, truncated_key=None))
    for seed in range(20):
        torch.manual_seed(seed)
        a = ours.sample()
        torch.manual_seed(seed)
        b = reference.sample()
        assert torch.equal(a["index"], b["index"]) and torch.equal(a["row"], b["row"])


def test_windows_are_consecutive_rows_of_one_long_enough_clip_and_reach_every_start():
    sampler = WindowSampler(CLIP, 10)
    assert sampler.num_clips == 4
    buffer = buffer_with(sampler)
    torch.manual_seed(0)
    starts = set()
    for _ in range(300):
        windows = buffer.sample().reshape(6, 10)
        assert (windows["row"].diff(dim=1) == 1).all()
        assert (windows["clip"] == windows["clip"][:, :1]).all()
        assert not (windows["clip"] == 2).any()  # the 7-row clip holds no window
        starts.update(windows["row"][:, 0].tolist())
    # every full window: clip 0 starts 0..13, clip 1 23..53, clip 3 only 70, clip 4 80..101
    expected = set(range(0, 14)) | set(range(23, 54)) | {70} | set(range(80, 102))
    assert starts == expected


def test_the_buffers_generator_makes_the_draws_reproducible():
    a = buffer_with(WindowSampler(CLIP, 10), generator=torch.Generator().manual_seed(3))
    b = buffer_with(WindowSampler(CLIP, 10), generator=torch.Generator().manual_seed(3))
    torch.manual_seed(0)
    first = a.sample()["row"]
    torch.manual_seed(1)  # the global state does not matter once the buffer has its own generator
    assert torch.equal(first, b.sample()["row"])


def test_bad_inputs():
    with pytest.raises(ValueError, match="no clip has 50 rows.*longest has 40"):
        WindowSampler(CLIP, 50)
    with pytest.raises(ValueError, match="slice_len"):
        WindowSampler(CLIP, 0)
    with pytest.raises(ValueError, match="no rows"):
        WindowSampler(torch.tensor([], dtype=torch.long), 5)
    with pytest.raises(ValueError, match="55 rows is not a whole number of 10-row windows"):
        WindowSampler(CLIP, 10).sample(None, 55)
