"""VGG16 cosine similarity (Villegas et al., NeurIPS 2019): higher is more similar, 1 for identical frames.

For every convolutional layer of VGG16 (its ReLU output), the cosine similarity of the two feature
vectors at each position (over channels), averaged over positions, then over the 13 layers.
Weights: torchvision's ImageNet VGG16 (vgg16-397923af.pth) from the hub cache or `weights_dir`.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import nn

from acvg_rl.evaluation.weights import load_state_dict

VGG16_FILE = "vgg16-397923af.pth"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class VGGCosineSimilarity(nn.Module):
    """Mean per-layer cosine similarity of VGG16 features of [..., 3, H, W] images in [-1, 1] -> [...].

    random_backbone=True (tests only) keeps a randomly initialised VGG16: the plumbing runs, the numbers
    mean nothing."""

    name = "vgg_cosine"
    higher_is_better = True

    def __init__(self, weights_dir: str | Path | None = None, random_backbone: bool = False, eps: float = 1e-8) -> None:
        super().__init__()
        self.random_backbone, self.eps = random_backbone, eps
        state = None if random_backbone else load_state_dict(VGG16_FILE, weights_dir)  # fails first if missing
        # VGG16's convolutional trunk only (configuration "D"); the classifier is never used
        self.features = torchvision.models.vgg.make_layers(torchvision.models.vgg.cfgs["D"])
        if state is not None:
            self.features.load_state_dict({k[len("features."):]: v for k, v in state.items() if k.startswith("features.")})
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        self.eval().requires_grad_(False)

    def _layer_outputs(self, x: torch.Tensor) -> list[torch.Tensor]:
        outputs = []
        last = max(i for i, layer in enumerate(self.features) if isinstance(layer, nn.ReLU))
        for i, layer in enumerate(self.features[:last + 1]):  # the final max-pool is never needed (16px works)
            x = layer(x)
            if isinstance(layer, nn.ReLU) and isinstance(self.features[i - 1], nn.Conv2d):
                outputs.append(x)
        return outputs

    @torch.no_grad()
    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        lead = pred.shape[:-3]
        x = torch.cat([pred.reshape(-1, *pred.shape[-3:]), target.reshape(-1, *target.shape[-3:])]).float()
        x = ((x.clamp(-1, 1) + 1) / 2 - self.mean) / self.std
        n = x.shape[0] // 2
        per_layer = []
        for f in self._layer_outputs(x):
            cos = F.cosine_similarity(f[:n], f[n:], dim=1, eps=self.eps)  # [N, h, w], over channels
            # two all-zero ReLU vectors are identical: count them as 1, not 0
            both_zero = (f[:n].abs().sum(1) == 0) & (f[n:].abs().sum(1) == 0)
            per_layer.append(torch.where(both_zero, torch.ones_like(cos), cos).flatten(1).mean(-1))
        return torch.stack(per_layer, -1).mean(-1).reshape(lead)
