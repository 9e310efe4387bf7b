"""Means with 95% intervals over windows (Student t), and paired intervals for differences and shares."""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import stats


def mean_ci(samples: np.ndarray, axis: int = 0, level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, low, high) over `axis` with the t interval mean +- t_{n-1} s / sqrt(n); n = 1 gives low = high = mean."""
    x = np.asarray(samples, dtype=np.float64)
    n = x.shape[axis]
    mean = x.mean(axis)
    if n < 2:
        return mean, mean.copy(), mean.copy()
    half = stats.t.ppf(0.5 + level / 2, n - 1) * x.std(axis, ddof=1) / math.sqrt(n)
    return mean, mean - half, mean + half


def share_ci(won: np.ndarray, gap: np.ndarray, level: float = 0.95, resamples: int = 2000,
             seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Share mean(won) / mean(gap) with a paired bootstrap interval: windows are resampled together, so
    both terms see the same windows. `won`, `gap`: [N, ...] per window. NaN where the mean gap is 0."""
    won, gap = np.asarray(won, dtype=np.float64), np.asarray(gap, dtype=np.float64)

    def ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(b != 0, a / np.where(b != 0, b, 1.0), np.nan)

    share = ratio(won.mean(0), gap.mean(0))
    n = won.shape[0]
    if n < 2:
        return share, share.copy(), share.copy()
    idx = np.random.default_rng(seed).integers(0, n, (resamples, n))
    boot = ratio(won[idx].mean(1), gap[idx].mean(1))  # [R, ...]
    with warnings.catch_warnings():  # a step where every resample's gap is 0: NaN, said so in the report
        warnings.simplefilter("ignore", RuntimeWarning)
        low = np.nanpercentile(boot, 100 * (0.5 - level / 2), axis=0)
        high = np.nanpercentile(boot, 100 * (0.5 + level / 2), axis=0)
    return share, low, high
