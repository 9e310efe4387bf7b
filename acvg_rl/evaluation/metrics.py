"""Frame metrics on images in [-1, 1] (rescaled to [0, 1]): PSNR and SSIM per frame."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def _unit(x: torch.Tensor) -> torch.Tensor:
    return ((x.float() + 1.0) / 2.0).clamp(0.0, 1.0)


def psnr(pred: torch.Tensor, target: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """Peak signal-to-noise ratio in dB of [..., C, H, W] images in [-1, 1]; returns [...]."""
    mse = (_unit(pred) - _unit(target)).pow(2).flatten(-3).mean(-1)
    return 10.0 * torch.log10(1.0 / mse.clamp_min(eps))


def _gaussian_window(size: int, sigma: float, channels: int) -> torch.Tensor:
    coords = torch.arange(size, dtype=torch.float32) - (size - 1) / 2
    g = torch.exp(-coords.pow(2) / (2 * sigma**2))
    g = g / g.sum()
    return (g[:, None] * g[None, :]).expand(channels, 1, size, size).contiguous()


def ssim(pred: torch.Tensor, target: torch.Tensor, window_size: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Structural similarity (Wang et al. 2004: Gaussian window 11, sigma 1.5, K1 0.01, K2 0.03) of
    [..., C, H, W] images in [-1, 1], averaged over channels and valid pixels; returns [...]."""
    lead = pred.shape[:-3]
    c, h, w = pred.shape[-3:]
    x = _unit(pred).reshape(-1, c, h, w)
    y = _unit(target).reshape(-1, c, h, w)
    size = min(window_size, h, w)
    win = _gaussian_window(size, sigma, c).to(x)
    blur = lambda z: F.conv2d(z, win, groups=c)  # noqa: E731 - valid convolution, as the reference code
    mu_x, mu_y = blur(x), blur(y)
    sxx = blur(x * x) - mu_x.pow(2)
    syy = blur(y * y) - mu_y.pow(2)
    sxy = blur(x * y) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x.pow(2) + mu_y.pow(2) + c1) * (sxx + syy + c2))
    return s.flatten(1).mean(-1).reshape(lead)
