"""Shared convolutional blocks of the motion-content generators (ACVG, ACPNet, VANet, MCNet).

Layouts follow the official ACVG TF2 code (src/acpnet.py): every encoder stage is a "same" conv + ReLU
whose output is kept as a skip and then max-pooled by 2; the decoder upsamples bilinearly, convolves
and adds the fused skip of that scale, and ends with a 1x1 conv over [features, x_t] and tanh.
Tensors are channels-first [B, C, H, W].
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn


def init_conv_(module: nn.Module) -> None:
    """Glorot-uniform weights and zero biases for every conv (the official code's initializer)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def conv_relu(in_channels: int, out_channels: int, kernel_size: int) -> nn.Sequential:
    """A stride-1 "same" conv followed by ReLU (odd kernels only, so padding is symmetric)."""
    if kernel_size % 2 != 1:
        raise ValueError(f"kernel sizes must be odd for 'same' padding, got {kernel_size}")
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2), nn.ReLU())


def tile_action(action: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """[B, m] -> [B, m, height, width]: the action repeated over space, ready to concatenate to a feature map."""
    return action[:, :, None, None].expand(-1, -1, height, width)


class ConvEncoder(nn.Module):
    """Stack of (conv + ReLU -> skip -> 2x max-pool) stages.

    forward(x [B, C, H, W]) -> (bottleneck [B, widths[-1], H/2^n, W/2^n], skips at H, H/2, ..., H/2^(n-1)).
    """

    def __init__(self, in_channels: int, widths: Sequence[int], kernel_sizes: Sequence[int]) -> None:
        super().__init__()
        if len(widths) != len(kernel_sizes):
            raise ValueError(f"{len(widths)} widths but {len(kernel_sizes)} kernel sizes")
        self.widths = tuple(int(w) for w in widths)
        stages, c = [], in_channels
        for w, k in zip(self.widths, kernel_sizes):
            stages.append(conv_relu(c, w, int(k)))
            c = w
        self.stages = nn.ModuleList(stages)
        init_conv_(self)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        skips = []
        for stage in self.stages:
            x = stage(x)
            skips.append(x)
            x = F.max_pool2d(x, 2)
        return x, skips


class Combination(nn.Module):
    """The combination block F+: concatenated bottleneck features -> three 3x3 conv + ReLU.

    Widths are (w_n, w_{n-1}, w_n) of the encoder, as the official comb_conv1..3 (128, 64, 128).
    """

    def __init__(self, in_channels: int, widths: Sequence[int], kernel_size: int = 3) -> None:
        super().__init__()
        w_last = widths[-1]
        w_mid = widths[-2] if len(widths) > 1 else widths[-1]
        self.out_channels = w_last
        self.net = nn.Sequential(
            conv_relu(in_channels, w_last, kernel_size),
            conv_relu(w_last, w_mid, kernel_size),
            conv_relu(w_mid, w_last, kernel_size),
        )
        init_conv_(self)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features)


class SkipFusion(nn.Module):
    """Per-scale residual fusion: at scale i, concat the skips of every path -> two 3x3 conv + ReLU of width w_i."""

    def __init__(self, in_widths: Sequence[Sequence[int]], widths: Sequence[int], kernel_size: int = 3) -> None:
        """in_widths[p][i]: channels of path p's skip at scale i; widths[i]: output channels at scale i."""
        super().__init__()
        fusers = []
        for i, w in enumerate(widths):
            c = sum(path[i] for path in in_widths)
            fusers.append(nn.Sequential(conv_relu(c, w, kernel_size), conv_relu(w, w, kernel_size)))
        self.fusers = nn.ModuleList(fusers)
        init_conv_(self)

    def forward(self, skips: Sequence[Sequence[torch.Tensor]]) -> list[torch.Tensor]:
        return [fuse(torch.cat([path[i] for path in skips], dim=1)) for i, fuse in enumerate(self.fusers)]


OUTPUT_MODES = ("tanh", "residual")


class Decoder(nn.Module):
    """Upsample-conv decoder with additive skips, then conv + [., x_t] + 1x1 conv, then the output:
    "tanh" (the official code) or "residual", x_t + F(...) clipped to [-1, 1] (the paper's
    x_{t+1} = x_t + F(x_t, o_t, a_t); its last layer starts at zero, so an untrained model copies the
    last frame and training only has to learn the change).

    forward(bottleneck [B, C, H/2^n, W/2^n], skips (fine to coarse), x_t [B, 3, H, W]) -> [B, 3, H, W] in [-1, 1].
    """

    def __init__(self, in_channels: int, widths: Sequence[int], out_channels: int = 3, kernel_size: int = 3,
                 output_mode: str = "tanh") -> None:
        super().__init__()
        if output_mode not in OUTPUT_MODES:
            raise ValueError(f"output_mode must be one of {OUTPUT_MODES}, got {output_mode!r}")
        self.output_mode = output_mode
        ups, c = [], in_channels
        for w in reversed(widths):  # coarse to fine: each conv matches the skip it is added to
            ups.append(conv_relu(c, w, kernel_size))
            c = w
        self.ups = nn.ModuleList(ups)
        self.refine = conv_relu(c, widths[0], kernel_size)
        # The last layer sees the current frame: the official decoder concatenates x_t before the 1x1 conv.
        self.head = nn.Conv2d(widths[0] + out_channels, out_channels, 1)
        init_conv_(self)
        if output_mode == "residual":
            nn.init.zeros_(self.head.weight)

    def forward(self, x: torch.Tensor, skips: Sequence[torch.Tensor], frame: torch.Tensor) -> torch.Tensor:
        for up, skip in zip(self.ups, reversed(skips)):
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
            x = up(x) + skip
        x = self.refine(x)
        out = self.head(torch.cat([x, frame], dim=1))
        if self.output_mode == "residual":
            return (frame + out).clamp(-1.0, 1.0)
        return torch.tanh(out)
