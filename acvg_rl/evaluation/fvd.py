"""Frechet Video Distance (Unterthiner et al. 2018): the Frechet distance between Gaussians fitted to I3D
features of real and predicted clips. Lower is better; a set against itself scores 0.

The I3D network is the TorchScript model the common FVD implementations load (StyleGAN-V,
fvd-comparison): i3d_torchscript.pt, from the hub cache or `weights_dir`. TorchScript is a program, not
pickle, but still only load a file from a source you trust.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from acvg_rl.evaluation.weights import find_weights

I3D_FILE = "i3d_torchscript.pt"
#: I3D halves time three times and then pools over 2 steps; the common FVD code refuses clips under 10 frames.
I3D_MIN_FRAMES = 10
I3D_SIZE = 224


def frechet_distance(features_a: np.ndarray | torch.Tensor, features_b: np.ndarray | torch.Tensor) -> float:
    """||mu_a - mu_b||^2 + Tr(S_a + S_b - 2 (S_a S_b)^(1/2)) of two [N, D] feature sets (N >= 2).

    Tr((S_a S_b)^(1/2)) = sum of sqrt(eigenvalues of S_a^(1/2) S_b S_a^(1/2)), a symmetric PSD matrix: stable
    without a general matrix square root."""
    a = np.asarray(features_a, dtype=np.float64)
    b = np.asarray(features_b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or min(len(a), len(b)) < 2:
        raise ValueError(f"frechet_distance needs two [N >= 2, D] feature sets, got {a.shape} and {b.shape}")
    mu_a, mu_b = a.mean(0), b.mean(0)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    w, v = np.linalg.eigh(cov_a)
    root_a = (v * np.sqrt(np.clip(w, 0, None))) @ v.T
    middle = np.linalg.eigvalsh(root_a @ cov_b @ root_a)
    trace_sqrt = np.sqrt(np.clip(middle, 0, None)).sum()
    return float(((mu_a - mu_b) ** 2).sum() + np.trace(cov_a) + np.trace(cov_b) - 2 * trace_sqrt)


class _RandomVideoFeatures(nn.Module):
    """Tests only: a random 3D conv net with I3D's call signature. Its FVD numbers mean nothing."""

    def __init__(self, dim: int = 16) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv3d(3, dim, 3, stride=(1, 4, 4)), nn.ReLU(), nn.AdaptiveAvgPool3d(1),
                                 nn.Flatten())

    def forward(self, videos: torch.Tensor, rescale: bool = False, resize: bool = False,
                return_features: bool = True) -> torch.Tensor:
        return self.net(videos)


class I3DFeatures(nn.Module):
    """I3D features ([N, 400], before the softmax) of [N, T, 3, H, W] clips in [-1, 1], T >= 10."""

    name = "fvd"
    higher_is_better = False

    def __init__(self, weights_dir: str | Path | None = None, random_backbone: bool = False,
                 device: torch.device = torch.device("cpu")) -> None:
        super().__init__()
        self.random_backbone = random_backbone
        if random_backbone:
            self.detector = _RandomVideoFeatures()
        else:
            self.detector = torch.jit.load(str(find_weights(I3D_FILE, weights_dir)), map_location=device).eval()
        self.size = 32 if random_backbone else I3D_SIZE

    @torch.no_grad()
    def forward(self, clips: torch.Tensor) -> torch.Tensor:
        if clips.dim() != 5 or clips.shape[2] != 3:
            raise ValueError(f"FVD clips must be [N, T, 3, H, W], got {list(clips.shape)}")
        n, t = clips.shape[:2]
        if t < I3D_MIN_FRAMES:
            raise ValueError(f"FVD needs clips of at least {I3D_MIN_FRAMES} frames (the I3D network's temporal "
                             f"extent), got {t}: predict a longer horizon or leave fvd out of the metrics")
        x = F.interpolate(clips.reshape(n * t, *clips.shape[2:]).float().clamp(-1, 1), size=(self.size, self.size),
                          mode="bilinear", align_corners=False)
        x = x.reshape(n, t, 3, self.size, self.size).permute(0, 2, 1, 3, 4).contiguous()  # [N, C, T, H, W]
        # inputs already in [-1, 1] at 224x224: the detector must neither rescale nor resize
        return self.detector(x, rescale=False, resize=False, return_features=True).float()


class FrechetVideoDistance:
    """Accumulates I3D features of real and predicted clips; `compute()` -> FVD."""

    def __init__(self, features: I3DFeatures) -> None:
        self.features = features
        self.real: list[torch.Tensor] = []
        self.fake: list[torch.Tensor] = []

    def update(self, pred: torch.Tensor, truth: torch.Tensor) -> None:
        self.fake.append(self.features(pred).cpu())
        self.real.append(self.features(truth).cpu())

    def compute(self) -> float:
        return frechet_distance(torch.cat(self.real).numpy(), torch.cat(self.fake).numpy())
