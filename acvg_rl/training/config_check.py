"""The train recipe's config, checked once before anything is built: one line per mistake.

`validate_config(cfg)` raises :class:`ConfigError` naming the key, the value given and what is allowed
(``batch_size=0: expected an integer >= 1``), so a typo costs a second instead of a traceback minutes
into a run. It checks types and ranges only; whether the data is good is the data layer's job.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from acvg_rl.config_rules import (BOOL, MAX_HORIZON, TEXT, ConfigError, check, check_device, fail, first_line, integer,
                                  lookup, number, one_of, optional, resolve)
from acvg_rl.data.dataset import IMAGE_SIZE_RANGE
from acvg_rl.data.disk_budget import size_problem
from acvg_rl.data.sources import FORMATS
from acvg_rl.models.registry import (ACTOR_KWARGS, GENERATOR_KWARGS, MODEL_NAMES, PARAMETER_FREE, build_discriminator,
                                     build_networks)
from acvg_rl.method.objective import NOISE_READERS
from acvg_rl.method.reconstruction_loss import STEP_WEIGHTINGS
from acvg_rl.training.trainer import LR_SCHEDULES

PHASES = ("generator", "actor", "dual")
PRECISIONS = ("auto", "fp32", "bf16")

def _probability_or_per_phase(v: Any) -> bool:
    def prob(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and 0 <= x <= 1
    if isinstance(v, dict):
        return all(k in PHASES and prob(x) for k, x in v.items())
    return prob(v)


def validate_config(cfg: DictConfig) -> None:
    """Refuse a config the train recipe cannot run with, naming the key (a ConfigError of one line)."""
    c = resolve(cfg)
    rules: dict[str, tuple[Callable[[Any], bool], str]] = {
        "seed": integer(0),
        "precision": one_of(*PRECISIONS),
        "channels_last": BOOL,
        "num_threads": optional(integer(1)),
        "run_dir": TEXT,
        "resume": one_of("auto", True, False),
        "context": integer(1, MAX_HORIZON),
        "horizon": integer(1, MAX_HORIZON),
        "test_horizon": integer(1, MAX_HORIZON),
        "batch_size": integer(1),
        "optim.lr": number(0, strict=True),
        "optim.actor_lr": optional(number(0, strict=True)),
        "optim.grad_clip": optional(number(0, strict=True)),
        "optim.schedule": one_of(*LR_SCHEDULES),
        "optim.warmup_steps": integer(0),
        "teacher_forcing": (_probability_or_per_phase, "a probability in [0, 1], or one per phase "
                                                       "({generator: p, actor: p, dual: p})"),
        "loss.reduction": one_of("sum", "mean"),
        "loss.step_weighting": one_of(*STEP_WEIGHTINGS),
        "loss.input_action_noise": number(0, strict=False, high=10.0),
        "loss.input_action_noise_share": number(0, strict=False, high=1.0),
        "loss.input_action_noise_on": one_of(*NOISE_READERS),
        "loss.margin_skips_generator": BOOL,
        "loss.separate_gradients": BOOL,
        "loss.actor_through_generator": BOOL,
        "health_every": integer(0),
        "loss.p_l1": number(0, strict=True),
        "loss.p_gdl": number(0, strict=True),
        "loss.p_action": number(0, strict=True),
        "loss.flow_weight": number(0, strict=False),
        "loss.gdl_weight": number(0, strict=False),
        "loss.adversarial": BOOL,
        "loss.adversarial_weight": number(0, strict=False),
        "loss.feature_matching_weight": number(0, strict=False),
        "loss.kl_weight": number(0, strict=False),
        "loss.margin": number(0, strict=False),
        "loss.discriminator_lr": optional(number(0, strict=True)),
        "loss.discriminator_kind": one_of("window", "patch"),
        "loss.discriminator": ((lambda v: isinstance(v, dict)), "a mapping of build_discriminator keywords"),
        "loss.patch_discriminator": ((lambda v: isinstance(v, dict)), "a mapping of build_discriminator keywords"),
        "phases.only": optional(one_of(*PHASES)),
        "phases.epoch_unit": one_of("windows", "clips"),
        "checkpoint_every": integer(1),
        "keep_checkpoints": integer(1),
        "log_every": integer(1),
        "eval.enabled": BOOL,
        "eval.split": one_of("train", "test"),
        "eval.max_windows": optional(integer(1)),
        "eval.batch_size": integer(1),
        "eval.stride": integer(1),
        "eval.interval.factor": integer(0),
        "eval.interval.horizon": integer(1),
        "eval.noise.sigma": number(0, strict=False),
        "eval.noise.seeds": ((lambda v: isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool)
                                                                      for x in v)), "a list of integer seeds"),
        "eval.action_effect": BOOL,
        "eval.references": ((lambda v: isinstance(v, list) and all(r in PARAMETER_FREE for r in v)),
                            f"a list of {', '.join(PARAMETER_FREE)}"),
        "record.enabled": BOOL,
        "record.num_clips": integer(1),
        "data.format": one_of(*FORMATS, "built"),
        "data.dataset_dir": TEXT,
        "data.action_noise": number(0, strict=False),
        "data.frame_stride": integer(1),
        "data.clip_length": integer(1),
        "data.clip_gap": integer(0),
    }
    for key, rule in rules.items():
        check(c, key, rule)
    check_device(c)
    _check_optim_betas(c)
    _check_phases(c)
    _check_model(c)
    _check_data(c)
    _check_networks(c)
    _check_init_checkpoint(c)


def _check_optim_betas(c: dict) -> None:
    betas = lookup(c, "optim.betas")
    ok = isinstance(betas, list) and len(betas) == 2 and all(
        isinstance(b, (int, float)) and not isinstance(b, bool) and 0 <= b < 1 for b in betas)
    if not ok:
        raise fail("optim.betas", betas, "two numbers in [0, 1)")


def _check_phases(c: dict) -> None:
    for name in PHASES:
        it = check(c, f"phases.{name}.iterations", optional(integer(0)))
        ep = check(c, f"phases.{name}.epochs", optional(number(0, strict=False)))
        if it is None and ep is None:
            raise ConfigError(f"config phases.{name}: set iterations or epochs (both are null)")


def _check_model(c: dict) -> None:
    trainable = tuple(n for n in MODEL_NAMES if n not in PARAMETER_FREE)
    check(c, "model.name", one_of(*trainable))
    kwargs = check(c, "model.kwargs", ((lambda v: isinstance(v, dict)), "a mapping of model keywords"))
    allowed = (*GENERATOR_KWARGS, *ACTOR_KWARGS, "image_channels")
    for key in kwargs:
        if key not in allowed:
            raise fail(f"model.kwargs.{key}", kwargs[key], f"a known keyword: {', '.join(allowed)}")
    widths = kwargs.get("widths")
    if widths is not None and not (isinstance(widths, list) and widths
                                   and all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in widths)):
        raise fail("model.kwargs.widths", widths, "a list of positive integers")


def _check_networks(c: dict) -> None:
    """The networks' own checks (an unknown output_mode, a frame size the widths do not divide, ...), the
    discriminator's included, run by building them on the meta device: nothing is allocated, and the mistake is one line before any data is built."""
    try:
        with torch.device("meta"):
            build_networks(c["model"]["name"], c["data"]["image_size"], 2, **c["model"]["kwargs"])
    except (ValueError, TypeError) as e:
        raise ConfigError(f"config model.kwargs: {e}") from None
    loss = c["loss"]
    if loss["adversarial"]:
        kind = loss["discriminator_kind"]
        key = "loss.discriminator" if kind == "window" else "loss.patch_discriminator"
        try:
            with torch.device("meta"):
                build_discriminator(c["data"]["image_size"], num_frames=c["context"] + c["horizon"],
                                    context=c["context"], kind=kind, **lookup(c, key))
        except (ValueError, TypeError) as e:
            raise ConfigError(f"config {key}: {e}") from None


def _check_data(c: dict) -> None:
    lo, hi = IMAGE_SIZE_RANGE
    size = check(c, "data.image_size", integer(lo))
    if size > hi or size % 8:
        raise fail("data.image_size", size, f"a multiple of 8 in [{lo}, {hi}] (the encoders halve it three times)")
    fmt = lookup(c, "data.format")
    if fmt == "gym":
        window = lookup(c, "context") + max(lookup(c, "horizon"), lookup(c, "test_horizon"))
        for key in ("data.num_train_frames", "data.num_test_frames"):
            ok, allowed = integer(window)
            check(c, key, (ok, f"{allowed} (context + max(horizon, test_horizon): one window)"))
        frames = [lookup(c, "data.num_train_frames"), lookup(c, "data.num_test_frames")]
        folder = lookup(c, "data.dataset_dir")
        if not (Path(str(folder)) / "metadata.json").exists():  # an existing dataset is reused: nothing written
            problem = size_problem(frames, size, str(folder))
            if problem:
                raise ConfigError(f"config data.num_train_frames={frames[0]} (data.num_test_frames={frames[1]}): "
                                  f"{problem}")
    else:
        check(c, "data.path", TEXT)
    if fmt != "built":  # a built dataset's clips are already cut: these only matter for a build
        clip = lookup(c, "data.clip_length")
        for key in ("horizon", "test_horizon"):
            window = lookup(c, "context") + lookup(c, key)
            if clip < window:
                raise ConfigError(f"config data.clip_length={clip}: shorter than the context + {key} window of "
                                  f"{window} frames; no window would fit in a clip")


def _check_init_checkpoint(c: dict) -> None:
    path = lookup(c, "init_checkpoint")
    if path is None:
        return
    if not isinstance(path, str) or not Path(path).is_file():
        raise fail("init_checkpoint", path, "null or an existing checkpoint file (checkpoints/ckpt_*.pt)")
    from acvg_rl.training.checkpoint import load_checkpoint_file

    try:  # verified here (hash, weights_only=True) so that a bad file is a config mistake, not a traceback
        state = load_checkpoint_file(path)
    except ValueError as e:
        raise ConfigError(f"config init_checkpoint={path!r}: {first_line(str(e))}") from None
    if not isinstance(state, dict) or not isinstance(state.get("model"), dict):
        raise ConfigError(f"config init_checkpoint={path!r}: holds no 'model' weights; expected a training "
                          f"checkpoint (checkpoints/ckpt_*.pt)")
