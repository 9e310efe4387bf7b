"""acvg-rl: action-conditioned video generation (ACVG) for robots, native to TorchRL."""

__version__ = "0.1.0"
