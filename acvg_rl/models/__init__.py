"""Networks of ACVG and the compared models; `build_networks(name)` builds any of them
(`acvg_rl.world_model.build_world_model(name)` composes them into a world model)."""

from acvg_rl.models.actor import Actor
from acvg_rl.models.baselines import CopyLast, LinearExtrapolation
from acvg_rl.models.blocks import Combination, ConvEncoder, Decoder, SkipFusion
from acvg_rl.models.conv_lstm import ConvLSTM, ConvLSTMCell
from acvg_rl.models.discriminator import Discriminator
from acvg_rl.models.generator import FramePredictor, Generator
from acvg_rl.models.mcnet import MCNet
from acvg_rl.models.patch_discriminator import PatchDiscriminator
from acvg_rl.models.registry import (
    ACTION_CONDITIONED,
    MODEL_NAMES,
    PARAMETER_FREE,
    build_discriminator,
    build_networks,
)

__all__ = [
    "ACTION_CONDITIONED",
    "Actor",
    "Combination",
    "ConvEncoder",
    "ConvLSTM",
    "ConvLSTMCell",
    "CopyLast",
    "Decoder",
    "Discriminator",
    "FramePredictor",
    "Generator",
    "LinearExtrapolation",
    "MCNet",
    "MODEL_NAMES",
    "PARAMETER_FREE",
    "PatchDiscriminator",
    "SkipFusion",
    "build_discriminator",
    "build_networks",
]
