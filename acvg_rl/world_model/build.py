"""Build any compared world model by name."""

from __future__ import annotations

from typing import Any

from acvg_rl.models.registry import build_networks
from acvg_rl.world_model.model import ACVGWorldModel


def build_world_model(name: str, image_size: int = 64, action_dim: int = 2, **kwargs: Any) -> ACVGWorldModel:
    """An `ACVGWorldModel` for one of `acvg_rl.models.MODEL_NAMES`: the networks of
    `acvg_rl.models.build_networks` (same arguments, defaults = the official ACVG code's) composed."""
    generator, actor = build_networks(name, image_size, action_dim, **kwargs)
    return ACVGWorldModel(generator, actor)
