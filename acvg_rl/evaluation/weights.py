"""Where pretrained metric backbones come from: the torch hub cache or an explicit folder. Nothing is downloaded."""

from __future__ import annotations

from pathlib import Path

import torch


class WeightsMissing(Exception):
    """A metric's weight file is not there: the metric is "not computed" (never scored by a random network)."""

    def __init__(self, file: str, folder: Path) -> None:
        self.file, self.folder = file, Path(folder)
        super().__init__(f"not computed: put {file} in {self.folder} (or set eval.weights_dir / weights_dir)")


def weights_folder(weights_dir: str | Path | None = None) -> Path:
    """`weights_dir`, else the torch hub cache: $TORCH_HOME/hub/checkpoints (~/.cache/torch/hub/checkpoints)."""
    if weights_dir is not None:
        return Path(weights_dir).expanduser()
    return Path(torch.hub.get_dir()) / "checkpoints"


def find_weights(file: str, weights_dir: str | Path | None = None) -> Path:
    """The path of `file` in the weights folder; WeightsMissing (with where to put it) if absent."""
    folder = weights_folder(weights_dir)
    path = folder / file
    if not path.is_file():
        raise WeightsMissing(file, folder)
    return path


def load_state_dict(file: str, weights_dir: str | Path | None = None) -> dict[str, torch.Tensor]:
    """A torchvision checkpoint's state dict, read with weights_only=True (no code runs)."""
    return torch.load(find_weights(file, weights_dir), map_location="cpu", weights_only=True)
