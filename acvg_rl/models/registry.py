"""Build the networks of any compared model (and the discriminator) by name.

`acvg_rl.world_model.build_world_model` composes them into an `ACVGWorldModel`; this module knows only
networks, so that models never import the world model built on them.
"""

from __future__ import annotations

from typing import Any

from torch import nn

from acvg_rl.models.actor import Actor
from acvg_rl.models.baselines import GENERATOR_VARIANTS, CopyLast, LinearExtrapolation
from acvg_rl.models.discriminator import Discriminator
from acvg_rl.models.generator import FramePredictor, Generator
from acvg_rl.models.mcnet import MCNet
from acvg_rl.models.patch_discriminator import PatchDiscriminator

MODEL_NAMES: tuple[str, ...] = ("acvg", "acvg_fa", "acpnet", "vanet", "mcnet", "copy_last", "linear")
#: Models whose predictions depend on the actions they are given.
ACTION_CONDITIONED: tuple[str, ...] = ("acvg", "acvg_fa", "acpnet")
#: Models with no trainable parameter.
PARAMETER_FREE: tuple[str, ...] = ("copy_last", "linear")

GENERATOR_KWARGS = ("widths", "encoder_kernels", "kernel_size", "convlstm_channels", "convlstm_layers",
                    "convlstm_activation", "action_join", "output_mode", "activation", "norm", "flow_scale", "action_head",
                    "action_standardize", "warp_interpolation", "warp_compose", "conv_init", "stochastic_channels")
#: The shared kwargs MCNet reads (its own architecture fixes the rest; see `_build_mcnet`).
MCNET_KWARGS = ("widths", "convlstm_channels")
ACTOR_KWARGS = {"actor_hidden": "hidden", "actor_conv_channels": "conv_channels", "actor_mlp_widths": "mlp_widths",
                "actor_dropout": "dropout", "actor_norm": "norm", "actor_action_bound": "action_bound",
                "actor_residual": "residual", "actor_standardize": "standardize",
                "actor_autoregression": "autoregression"}


def build_networks(name: str, image_size: int = 64, action_dim: int = 2,
                   **kwargs: Any) -> tuple[FramePredictor, Actor | None]:
    """(frame predictor, actor or None) of one of MODEL_NAMES, defaults = the official ACVG code's.

    Generator kwargs (ignored by copy_last / linear):
      widths=(32, 64, 128), encoder_kernels=(5, 5, 3), kernel_size=3 (ConvLSTM, combination, fusion,
      decoder), convlstm_channels=None (= widths[-1] = 128), convlstm_layers=1, convlstm_activation="relu",
      action_join="bottleneck" | "input" (where a_t meets the motion path, or the content path for acpnet),
      output_mode="tanh" (official) | "residual" (x_t + F, the paper's eq. 3), activation="relu" (official) |
      "leaky_relu" | "gelu", norm="none" (official) | "group", flow_scale=1.0 (o_t's factor at the motion input),
      action_head=False (True: the last layer is H_0 + sum_k a_k H_k, linear in the action),
      action_standardize=False (True: the generator reads (a - mean) / std of the training actions),
      warp_interpolation="bilinear" | "bicubic" (how output_mode="warp" samples x_t),
      warp_compose=False (True: an imagined rollout's displacements are composed onto the last real frame,
      sampled once, instead of resampling every prediction again), conv_init="xavier" (official) | "kaiming"
      (He-uniform with the activation's gain for the hidden convolutions), stochastic_channels=0 (z > 0: a
      latent variable z_t [z, H/8, W/8] per step, from a learned prior; `Generator`).
    Actor kwargs (acvg only): actor_hidden=None (= action_dim, official), actor_conv_channels=32,
      actor_mlp_widths=(128, 64, 128, 32), actor_dropout=0.2, actor_norm="layer" | "batch" | "none",
      actor_action_bound=None (linear output) or b (b * tanh), actor_residual=False (True: a_t + change),
      actor_standardize=False (True: the actor reads, and changes, actions in units of the training std),
      actor_autoregression=0 (k > 0, with actor_residual: the change is added to a linear prediction from the
      last k actions, fitted on the training actions by the recipe).
    Other: image_channels=3.
    mcnet is its own network (`acvg_rl.models.mcnet.MCNet`, the public MCNet code's architecture): it reads
      gf = widths[0] (default 64, the code's gf_dim; scales gf/2gf/4gf) and convlstm_channels (default 4gf)
      and ignores the other generator kwargs (its kernels, ReLUs, tanh ConvLSTM and tanh output are its code's).
    """
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}; choose one of {MODEL_NAMES}")
    unknown = set(kwargs) - set(GENERATOR_KWARGS) - set(ACTOR_KWARGS) - {"image_channels"}
    if unknown:
        raise TypeError(f"unknown world-model kwargs {sorted(unknown)}; generator: {GENERATOR_KWARGS}, "
                        f"actor: {tuple(ACTOR_KWARGS)}, other: ('image_channels',)")
    image_channels = int(kwargs.get("image_channels", 3))
    if name == "copy_last":
        return CopyLast(image_size, action_dim, image_channels), None
    if name == "linear":
        return LinearExtrapolation(image_size, action_dim, image_channels), None
    if name == "mcnet":
        mcnet_kwargs = {k: kwargs[k] for k in MCNET_KWARGS if k in kwargs}
        return _build_mcnet(image_size, action_dim, image_channels, **mcnet_kwargs), None
    # The variant sets where the action enters; an explicit kwarg (e.g. action_join) overrides it.
    gen_kwargs = {**GENERATOR_VARIANTS[name], **{k: kwargs[k] for k in GENERATOR_KWARGS if k in kwargs}}
    generator = Generator(image_size=image_size, action_dim=action_dim, image_channels=image_channels, **gen_kwargs)
    actor = None
    if name == "acvg":
        actor_kwargs = {ACTOR_KWARGS[k]: v for k, v in kwargs.items() if k in ACTOR_KWARGS}
        actor = Actor(action_dim=action_dim, latent_shape=generator.latent_shape, **actor_kwargs)
    return generator, actor


def _build_mcnet(image_size: int, action_dim: int, image_channels: int, widths=None,
                 convlstm_channels: int | None = None) -> MCNet:
    # A preset shares `widths` across models: MCNet's base width is the first (its scales are gf, 2gf, 4gf by
    # construction: widths 8/16/32 are exactly MCNet at gf = 8; convlstm_channels, when a preset sets it, is
    # shared too, as the cpu preset's 48 is). Kernels, non-linearities and the
    # output are MCNet's own, so output_mode, activation, convlstm_activation, norm, action_* do not apply.
    gf = 64 if widths is None else int(tuple(widths)[0])
    return MCNet(image_size=image_size, action_dim=action_dim, gf=gf, convlstm_channels=convlstm_channels,
                 image_channels=image_channels)


DISCRIMINATOR_KINDS = ("window", "patch")


def build_discriminator(image_size: int = 64, num_frames: int = 15, context: int = 5, kind: str = "window",
                        **kwargs: Any) -> nn.Module:
    """The adversarial term's discriminator over a K + T window (num_frames = K + T, context = K).

    kind="window": one logit per window (MCNet's, the official code's); kwargs: image_channels=3,
    widths=(32, 64, 32, 32), kernel_sizes=(5, 5, 5, 3), negative_slope=0.2.
    kind="patch": one logit per patch of every predicted frame beside its predecessor, at several scales
    (`PatchDiscriminator`); kwargs: widths=(16, 32), scales=2, negative_slope=0.2, image_channels=3.
    """
    if kind == "window":
        return Discriminator(image_size=image_size, num_frames=num_frames, **kwargs)
    if kind == "patch":
        return PatchDiscriminator(image_size=image_size, num_frames=num_frames, context=context, **kwargs)
    raise ValueError(f"discriminator kind must be one of {DISCRIMINATOR_KINDS}, got {kind!r}")
