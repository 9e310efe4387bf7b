"""LPIPS (Zhang et al. 2018) with the AlexNet trunk, through the `lpips` package: lower is more similar.

The package ships its calibrated linear layers in its wheel; the AlexNet trunk is torchvision's ImageNet
model (alexnet-owt-7be5be79.pth), read here from the hub cache or `weights_dir` instead of downloaded.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import lpips
import torch
import torchvision
from torch import nn

from acvg_rl.evaluation.weights import load_state_dict

ALEXNET_FILE = "alexnet-owt-7be5be79.pth"


class LPIPSMetric(nn.Module):
    """LPIPS distance of [..., 3, H, W] images in [-1, 1] -> [...].

    random_backbone=True (tests only) keeps lpips's randomly initialised trunk: the plumbing runs, the
    numbers mean nothing."""

    name = "lpips"
    higher_is_better = False

    def __init__(self, weights_dir: str | Path | None = None, random_backbone: bool = False) -> None:
        super().__init__()
        self.random_backbone = random_backbone
        trunk = None if random_backbone else load_state_dict(ALEXNET_FILE, weights_dir)  # fails first if missing
        with warnings.catch_warnings():  # lpips passes torchvision its deprecated `pretrained=False`
            warnings.simplefilter("ignore", UserWarning)
            # pnet_rand=True: lpips builds the trunk without asking torchvision to download weights.
            self.net = lpips.LPIPS(net="alex", version="0.1", pretrained=True, pnet_rand=True, verbose=False)
        if trunk is not None:
            features = torchvision.models.alexnet().features  # only the convolutional trunk is used
            features.load_state_dict({k[len("features."):]: v for k, v in trunk.items() if k.startswith("features.")})
            for slice_ in (self.net.net.slice1, self.net.net.slice2, self.net.net.slice3, self.net.net.slice4,
                           self.net.net.slice5):
                for index, layer in slice_.named_children():  # the slices hold alexnet.features[index]
                    layer.load_state_dict(features[int(index)].state_dict())
        self.eval().requires_grad_(False)

    @torch.no_grad()
    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        lead = pred.shape[:-3]
        x, y = pred.reshape(-1, *pred.shape[-3:]).float(), target.reshape(-1, *target.shape[-3:]).float()
        return self.net(x.clamp(-1, 1), y.clamp(-1, 1)).reshape(lead)
