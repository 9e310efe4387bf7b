"""Discriminator over a whole window: context frames followed by real or predicted future frames.

MCNet-style, as the official code (src/acpnet.py `Discriminator`): the K+T frames are stacked on the
channel axis; four (conv + LeakyReLU -> BatchNorm -> 2x max-pool) stages with widths (32, 64, 32, 32)
and kernels (5, 5, 5, 3); then a linear layer. The official head emits T logits per remaining pixel;
here one logit per window ([B]), the usual GAN form.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn


class Discriminator(nn.Module):
    """frames [B, K+T, 3, H, W] in [-1, 1] -> logits [B] (real > 0)."""

    def __init__(
        self,
        image_size: int = 64,
        num_frames: int = 15,
        image_channels: int = 3,
        widths: Sequence[int] = (32, 64, 32, 32),
        kernel_sizes: Sequence[int] = (5, 5, 5, 3),
        negative_slope: float = 0.2,
    ) -> None:
        super().__init__()
        if len(widths) != len(kernel_sizes):
            raise ValueError(f"{len(widths)} widths but {len(kernel_sizes)} kernel sizes")
        if image_size % 2 ** len(widths):
            raise ValueError(f"image_size {image_size} is not a multiple of 2**{len(widths)}")
        self.image_size, self.num_frames, self.image_channels = int(image_size), int(num_frames), int(image_channels)
        layers, c = [], num_frames * image_channels
        for w, k in zip(widths, kernel_sizes):
            layers += [nn.Conv2d(c, w, k, padding=k // 2), nn.LeakyReLU(negative_slope), nn.BatchNorm2d(w),
                       nn.MaxPool2d(2)]
            c = w
        self.features = nn.Sequential(*layers, nn.Flatten())
        side = image_size // 2 ** len(widths)
        self.head = nn.Linear(c * side * side, 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.head.weight, 0.0, 0.02)
        nn.init.zeros_(self.head.bias)

    def forward(self, frames: torch.Tensor, return_features: bool = False):
        """-> logits [B]; with return_features, (logits, every stage's activations)."""
        b, n, c, h, w = frames.shape
        if (n, c, h, w) != (self.num_frames, self.image_channels, self.image_size, self.image_size):
            raise ValueError(f"expected frames [B, {self.num_frames}, {self.image_channels}, {self.image_size}, "
                             f"{self.image_size}], got {list(frames.shape)}")
        x = frames.reshape(b, n * c, h, w)
        if not return_features:
            return self.head(self.features(x)).squeeze(-1)
        stages = []
        for i, layer in enumerate(self.features[:-1]):  # (conv, LeakyReLU, BatchNorm, max-pool) per stage
            x = layer(x)
            if i % 4 == 3:
                stages.append(x)
        return self.head(self.features[-1](x)).squeeze(-1), stages

    def td_module(self, in_key: str = "frame", out_key: str = "logit") -> TensorDictModule:
        """TensorDictModule over a tensordict of batch [B] holding in_key [B, K+T, 3, H, W] -> out_key [B]."""
        return TensorDictModule(self, in_keys=[in_key], out_keys=[out_key])
