"""A small synthetic (video, action) dataset for recipe tests: a camera panning over a texture at a
speed set by its action, so the frames depend on the actions."""

from pathlib import Path

import numpy as np

from acvg_rl.data.dataset import BuildOptions, build_dataset
from acvg_rl.data.episode import Episode


def panning_episodes(num_train: int = 6, num_test: int = 2, length: int = 60, size: int = 32, seed: int = 0):
    rng = np.random.default_rng(seed)
    for i in range(num_train + num_test):
        texture = rng.integers(0, 255, (size, size * 8, 3), dtype=np.uint8)
        actions = np.clip(np.cumsum(rng.normal(0, 0.3, (length, 2)), 0), -1, 1).astype(np.float32)
        pos = (np.cumsum(2 + np.round(2 * actions[:, 0])).astype(int)) % (size * 7)
        frames = np.stack([texture[:, p:p + size] for p in pos])
        yield Episode(frames, actions, "synthetic", f"pan{i}", "train" if i < num_train else "test")


def build_panning_dataset(root: Path, size: int = 32, train_window: int = 7, test_window: int = 9) -> Path:
    return build_dataset(panning_episodes(size=size), root,
                         BuildOptions(image_size=size, train_window=train_window, test_window=test_window),
                         progress=False)
