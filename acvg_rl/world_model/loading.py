"""A trained run's model.pt: write it, and load it back as a ready world model."""

from __future__ import annotations

from pathlib import Path

import torch

from acvg_rl.world_model.actions import ActionConvention
from acvg_rl.world_model.build import build_world_model
from acvg_rl.world_model.model import ACVGWorldModel
from acvg_rl.world_model.model_file import read_model_file


def save_world_model(path: str | Path, model: ACVGWorldModel, name: str, image_size: int, action_dim: int,
                     model_kwargs: dict, action_convention: ActionConvention | None = None) -> Path:
    """Write model.pt: the weights, how to rebuild the model and, if given, its action convention (tensors
    and plain values only, so it loads with weights_only=True)."""
    record = {"model": model.state_dict(), "model_name": name, "image_size": image_size, "action_dim": action_dim,
              "model_kwargs": model_kwargs}
    convention = action_convention or model.action_convention
    if convention is not None:
        record.update(convention.as_record())
    torch.save(record, path)
    return Path(path)


def model_from_record(record: dict, device: torch.device | str = "cpu", channels_last: bool = False) -> ACVGWorldModel:
    """The world model a model.pt record describes, with its weights and action convention, in eval mode;
    with `channels_last`, its convolution weights laid out NHWC (the same results to float rounding, faster
    convolutions at few channels on CPUs: benchmarks/results.md, "Planning")."""
    model = build_world_model(record["model_name"], record["image_size"], record["action_dim"], **record["model_kwargs"])
    model.load_state_dict(record["model"])
    model.action_convention = ActionConvention.from_record(record)
    layout = torch.channels_last if channels_last else torch.preserve_format
    return model.to(device, memory_format=layout).eval()


def load_world_model(path: str | Path, device: torch.device | str = "cpu", channels_last: bool = True) -> ACVGWorldModel:
    """The trained world model of a run folder of `recipes/train_acvg.py` (or of its model.pt), ready for
    agents: the trained preset rebuilt, its weights loaded, in eval mode and frozen (no parameter requires a
    gradient), with the action convention it was trained with (`model.action_convention`, None for runs
    saved before it was recorded), its weights channels_last (NHWC, as it was trained; `channels_last=False`
    for NCHW). An `ImaginationEnv` over it imagines without autograd unless built with `differentiable=True`."""
    model = model_from_record(read_model_file(path), device, channels_last)
    model.requires_grad_(False)
    return model
