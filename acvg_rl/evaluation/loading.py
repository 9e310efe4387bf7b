"""Rebuild a trained world model from a run's model.pt (written by recipes/train_acvg.py)."""

from __future__ import annotations

from pathlib import Path

import torch

from acvg_rl.models.registry import build_world_model
from acvg_rl.world_model.rollout import WorldModel


def load_run_model(path: str | Path, device: torch.device = torch.device("cpu")) -> tuple[WorldModel, dict]:
    """(world model with its trained weights, the saved record). `path` is a run folder or its model.pt;
    loaded with weights_only=True."""
    path = Path(path)
    if path.is_dir():
        path = path / "model.pt"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no model.pt (is this a finished run folder of recipes/train_acvg.py?)")
    record = torch.load(path, map_location=device, weights_only=True)
    model = build_world_model(record["model_name"], record["image_size"], record["action_dim"], **record["model_kwargs"])
    model.load_state_dict(record["model"])
    return model.to(device).eval(), record
