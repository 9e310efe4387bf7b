"""acvg-rl: action-conditioned video generation (ACVG) for robots, native to TorchRL."""

__version__ = "0.1.0"


def load_world_model(path, device="cpu", channels_last=True):
    """A trained run (its folder or model.pt) as a frozen world model in eval mode, its weights channels_last
    unless told otherwise: `acvg_rl.world_model.load_world_model`."""
    from acvg_rl.world_model.loading import load_world_model as load

    return load(path, device, channels_last)


def run_dataset(path):
    """The dataset folder a run (its folder or model.pt) was trained on, from its config.yaml:
    `acvg_rl.evaluation.run_config.run_dataset`."""
    from acvg_rl.evaluation.run_config import run_dataset as dataset

    return dataset(path)
