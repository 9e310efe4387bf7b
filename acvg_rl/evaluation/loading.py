"""A run's model.pt: the trained weights and how to rebuild the model (written by recipes/train_acvg.py)."""

from __future__ import annotations

from pathlib import Path

import torch

from acvg_rl.world_model.actions import ActionConvention
from acvg_rl.world_model.loading import model_from_record, save_world_model
from acvg_rl.world_model.model import ACVGWorldModel

__all__ = ["load_run_model", "model_from_record", "save_run_model"]


def save_run_model(path: str | Path, model: ACVGWorldModel, name: str, image_size: int, action_dim: int,
                   model_kwargs: dict, action_convention: ActionConvention | None = None) -> Path:
    """Write model.pt: everything `load_run_model` needs (`acvg_rl.world_model.save_world_model`)."""
    return save_world_model(path, model, name, image_size, action_dim, model_kwargs, action_convention)


def load_run_model(path: str | Path, device: torch.device = torch.device("cpu"),
                   channels_last: bool = False) -> tuple[ACVGWorldModel, dict]:
    """(world model with its trained weights, the saved record). `path` is a run folder or its model.pt, read
    by `acvg_rl.world_model.model_file.read_model_file` (a one-line ModelFileError for a bad one); with
    `channels_last`, its weights laid out NHWC (`model_from_record`)."""
    from acvg_rl.world_model.model_file import read_model_file

    record = read_model_file(path)  # checked (file, record, declared size) before the model is built
    return model_from_record(record, device, channels_last), record
