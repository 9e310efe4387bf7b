"""Tiny models and batches shared by the training tests."""

import torch
from tensordict import TensorDict

from acvg_rl.data.transforms import flow_maps
from acvg_rl.models.registry import build_discriminator
from acvg_rl.world_model import build_world_model
from acvg_rl.training.trainer import TrainerConfig

TINY = dict(widths=[4, 8, 8], convlstm_channels=8, actor_conv_channels=4, actor_mlp_widths=[8, 8])
K, T, SIZE = 2, 3, 16


def tiny_world_model(name: str = "acvg"):
    torch.manual_seed(0)
    kwargs = TINY if name == "acvg" else {k: v for k, v in TINY.items() if not k.startswith("actor")}
    return build_world_model(name, SIZE, 2, **kwargs)


def tiny_discriminator():
    torch.manual_seed(1)
    return build_discriminator(SIZE, num_frames=K + T, widths=(4, 4, 4, 4))


def batch_sampler(seed: int = 0, batch_size: int = 2):
    """Random [B, K+T] windows drawn from torch's global RNG (as the replay buffer's sampler does)."""
    def sample():
        frame = torch.rand(batch_size, K + T, 3, SIZE, SIZE) * 2 - 1
        action = torch.rand(batch_size, K + T, 2) * 2 - 1
        return TensorDict(frame=frame, flow=flow_maps(frame), action=action, batch_size=[batch_size, K + T])
    return sample


def trainer_config(**overrides) -> TrainerConfig:
    base = dict(phases=["generator", "actor", "dual"], steps={"generator": 3, "actor": 3, "dual": 3}, context=K,
                lr=1e-3, checkpoint_every=2, log_every=1, progress=False)
    base.update(overrides)
    return TrainerConfig(**base)
