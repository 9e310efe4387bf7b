"""A multi-scale patch discriminator over consecutive frames (PatchGAN, Isola et al. 2017; multi-scale as
pix2pixHD, Wang et al. 2018), for the adversarial term against the far frames' blur.

The window discriminator (acvg_rl/models/discriminator.py) gives one logit per K+T window: a blur spread over
twenty frames moves it little. This one judges every predicted frame x_t beside its predecessor x_{t-1} (the
last context frame before the first), so the motion between them is judged too, and it emits one logit per
patch: each receptive field (about 18 pixels at the first scale) must look like a real frame's. At scale s
the pair is first average-pooled by 2**s, so the coarser scales see larger patches. The logits of every
frame, patch and scale are returned flat, so the usual BCE over them is the mean patch loss.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn


class _PatchNet(nn.Module):
    """One scale: (conv k4 s2 + LeakyReLU) per width, then a 3x3 conv to one logit per position."""

    def __init__(self, in_channels: int, widths: Sequence[int], negative_slope: float) -> None:
        super().__init__()
        layers, c = [], in_channels
        for w in widths:
            layers.append(nn.Sequential(nn.Conv2d(c, w, 4, stride=2, padding=1), nn.LeakyReLU(negative_slope)))
            c = w
        self.stages = nn.ModuleList(layers)
        self.head = nn.Conv2d(c, 1, 3, padding=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        features = []
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return self.head(x), features


class PatchDiscriminator(nn.Module):
    """frames [B, K+T, 3, H, W] in [-1, 1] -> logits [B, N] (real > 0), N = T x the patches of every scale.

    Args:
        image_size: square frame side; a multiple of 2**(len(widths) + scales - 1).
        num_frames: K + T, the window's length.
        context: K, the observed frames; frames K..K+T-1 are judged, each with its predecessor.
        widths: channels of the stride-2 stages of each scale.
        scales: how many scales (1: full resolution only; 2 adds half resolution, ...).
        negative_slope: of the LeakyReLUs.
        image_channels: 3 for RGB.
    """

    def __init__(self, image_size: int = 64, num_frames: int = 15, context: int = 5,
                 widths: Sequence[int] = (16, 32), scales: int = 2, negative_slope: float = 0.2,
                 image_channels: int = 3) -> None:
        super().__init__()
        widths = tuple(int(w) for w in widths)
        if not widths or scales < 1:
            raise ValueError(f"a patch discriminator needs at least one width and one scale, got widths={widths}, "
                             f"scales={scales}")
        if not 1 <= context < num_frames:
            raise ValueError(f"context {context} must be at least 1 and less than num_frames {num_frames}")
        down = 2 ** (len(widths) + scales - 1)
        if image_size % down:
            raise ValueError(f"image_size {image_size} is not a multiple of 2**(len(widths) + scales - 1) = {down}")
        self.image_size, self.num_frames, self.context = int(image_size), int(num_frames), int(context)
        self.image_channels = int(image_channels)
        self.nets = nn.ModuleList(_PatchNet(2 * image_channels, widths, negative_slope) for _ in range(scales))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.normal_(m.weight, 0.0, 0.02)  # pix2pix's initialisation
                nn.init.zeros_(m.bias)

    def forward(self, frames: torch.Tensor, return_features: bool = False):
        """-> logits [B, N]; with return_features, (logits, every stage's activations of every scale)."""
        b, n, c, h, w = frames.shape
        if (n, c, h, w) != (self.num_frames, self.image_channels, self.image_size, self.image_size):
            raise ValueError(f"expected frames [B, {self.num_frames}, {self.image_channels}, {self.image_size}, "
                             f"{self.image_size}], got {list(frames.shape)}")
        k = self.context
        pairs = torch.cat([frames[:, k - 1:-1], frames[:, k:]], dim=2).reshape(b * (n - k), 2 * c, h, w)
        logits, features = [], []
        for scale, net in enumerate(self.nets):
            x = F.avg_pool2d(pairs, 2 ** scale) if scale else pairs
            out, feats = net(x)
            logits.append(out.reshape(b, -1))
            features += feats
        logits = torch.cat(logits, dim=1)
        return (logits, features) if return_features else logits
