"""The train recipe's config, checked once before anything is built: one line per mistake.

`validate_config(cfg)` raises :class:`ConfigError` naming the key, the value given and what is allowed
(``batch_size=0: expected an integer >= 1``), so a typo costs a second instead of a traceback minutes
into a run. It checks types and ranges only; whether the data is good is the data layer's job.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError, MissingMandatoryValue

from acvg_rl.data.dataset import IMAGE_SIZE_RANGE
from acvg_rl.data.sources import FORMATS
from acvg_rl.models.registry import ACTOR_KWARGS, GENERATOR_KWARGS, MODEL_NAMES, PARAMETER_FREE, build_networks
from acvg_rl.method.reconstruction_loss import STEP_WEIGHTINGS
from acvg_rl.training.trainer import LR_SCHEDULES

PHASES = ("generator", "actor", "dual")
PRECISIONS = ("auto", "fp32", "bf16")
_CUDA = re.compile(r"cuda(:\d+)?")


class ConfigError(ValueError):
    """A config value the recipe cannot run with: the message names the key, the value and what is allowed."""


def _int(minimum: int) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= minimum), f"an integer >= {minimum}"


def _number(low: float, *, strict: bool) -> tuple[Callable[[Any], bool], str]:
    def ok(v: Any) -> bool:
        return (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                and (v > low if strict else v >= low))
    return ok, f"a number {'>' if strict else '>='} {low:g}"


def _optional(check: tuple[Callable[[Any], bool], str]) -> tuple[Callable[[Any], bool], str]:
    ok, what = check
    return (lambda v: v is None or ok(v)), f"null or {what}"


def _one_of(*choices: Any) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: v in choices), "one of " + ", ".join(map(str, choices))


_BOOL = ((lambda v: isinstance(v, bool)), "true or false")
_TEXT = ((lambda v: isinstance(v, str) and v.strip() != ""), "a non-empty text")


def _probability_or_per_phase(v: Any) -> bool:
    def prob(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and 0 <= x <= 1
    if isinstance(v, dict):
        return all(k in PHASES and prob(x) for k, x in v.items())
    return prob(v)


def _lookup(cfg: dict, key: str) -> Any:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"config key {key} is missing (see configs/train.yaml)")
        node = node[part]
    return node


def _fail(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"config {key}={value!r}: expected {allowed}")


def _check(cfg: dict, key: str, rule: tuple[Callable[[Any], bool], str]) -> Any:
    value = _lookup(cfg, key)
    ok, allowed = rule
    if not ok(value):
        raise _fail(key, value, allowed)
    return value


def validate_config(cfg: DictConfig) -> None:
    """Refuse a config the train recipe cannot run with, naming the key (a ConfigError of one line)."""
    try:
        c = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except MissingMandatoryValue as e:
        raise ConfigError(f"config {e.full_key} is not set: give it on the command line ({e.full_key}=...)") from None
    except InterpolationResolutionError as e:
        raise ConfigError(f"config {e.full_key}: cannot be resolved ({e.msg})") from None
    rules: dict[str, tuple[Callable[[Any], bool], str]] = {
        "seed": _int(0),
        "precision": _one_of(*PRECISIONS),
        "channels_last": _BOOL,
        "num_threads": _optional(_int(1)),
        "run_dir": _TEXT,
        "resume": _one_of("auto", True, False),
        "context": _int(1),
        "horizon": _int(1),
        "test_horizon": _int(1),
        "batch_size": _int(1),
        "optim.lr": _number(0, strict=True),
        "optim.actor_lr": _optional(_number(0, strict=True)),
        "optim.grad_clip": _optional(_number(0, strict=True)),
        "optim.schedule": _one_of(*LR_SCHEDULES),
        "optim.warmup_steps": _int(0),
        "teacher_forcing": (_probability_or_per_phase, "a probability in [0, 1], or one per phase "
                                                       "({generator: p, actor: p, dual: p})"),
        "loss.reduction": _one_of("sum", "mean"),
        "loss.step_weighting": _one_of(*STEP_WEIGHTINGS),
        "loss.margin_skips_generator": _BOOL,
        "loss.separate_gradients": _BOOL,
        "loss.actor_through_generator": _BOOL,
        "health_every": _int(0),
        "loss.p_l1": _number(0, strict=True),
        "loss.p_gdl": _number(0, strict=True),
        "loss.p_action": _number(0, strict=True),
        "loss.flow_weight": _number(0, strict=False),
        "loss.gdl_weight": _number(0, strict=False),
        "loss.adversarial": _BOOL,
        "loss.adversarial_weight": _number(0, strict=False),
        "loss.margin": _number(0, strict=False),
        "loss.discriminator_lr": _optional(_number(0, strict=True)),
        "loss.discriminator": ((lambda v: isinstance(v, dict)), "a mapping of build_discriminator keywords"),
        "phases.only": _optional(_one_of(*PHASES)),
        "phases.epoch_unit": _one_of("windows", "clips"),
        "checkpoint_every": _int(1),
        "keep_checkpoints": _int(1),
        "log_every": _int(1),
        "eval.enabled": _BOOL,
        "eval.split": _one_of("train", "test"),
        "eval.max_windows": _optional(_int(1)),
        "eval.batch_size": _int(1),
        "eval.stride": _int(1),
        "eval.interval.factor": _int(0),
        "eval.interval.horizon": _int(1),
        "eval.noise.sigma": _number(0, strict=False),
        "eval.noise.seeds": ((lambda v: isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool)
                                                                      for x in v)), "a list of integer seeds"),
        "eval.action_effect": _BOOL,
        "eval.references": ((lambda v: isinstance(v, list) and all(r in PARAMETER_FREE for r in v)),
                            f"a list of {', '.join(PARAMETER_FREE)}"),
        "record.enabled": _BOOL,
        "record.num_clips": _int(1),
        "data.format": _one_of(*FORMATS, "built"),
        "data.dataset_dir": _TEXT,
        "data.action_noise": _number(0, strict=False),
        "data.frame_stride": _int(1),
        "data.clip_length": _int(1),
        "data.clip_gap": _int(0),
    }
    for key, rule in rules.items():
        _check(c, key, rule)
    _check_device(c)
    _check_optim_betas(c)
    _check_phases(c)
    _check_model(c)
    _check_data(c)
    _check_networks(c)
    _check_init_checkpoint(c)


def _check_device(c: dict) -> None:
    device = _lookup(c, "device")
    if device == "auto" or device == "cpu":
        return
    if not (isinstance(device, str) and _CUDA.fullmatch(device)):
        raise _fail("device", device, "auto, cpu, cuda or cuda:N")
    if not torch.cuda.is_available():
        raise ConfigError(f"config device={device!r}: expected a CUDA device, but torch sees none here; use device=cpu or auto")
    index = int(device.split(":")[1]) if ":" in device else 0
    if index >= torch.cuda.device_count():
        raise _fail("device", device, f"cuda:0 .. cuda:{torch.cuda.device_count() - 1} (the devices present)")


def _check_optim_betas(c: dict) -> None:
    betas = _lookup(c, "optim.betas")
    ok = isinstance(betas, list) and len(betas) == 2 and all(
        isinstance(b, (int, float)) and not isinstance(b, bool) and 0 <= b < 1 for b in betas)
    if not ok:
        raise _fail("optim.betas", betas, "two numbers in [0, 1)")


def _check_phases(c: dict) -> None:
    for name in PHASES:
        it = _check(c, f"phases.{name}.iterations", _optional(_int(0)))
        ep = _check(c, f"phases.{name}.epochs", _optional(_number(0, strict=False)))
        if it is None and ep is None:
            raise ConfigError(f"config phases.{name}: set iterations or epochs (both are null)")


def _check_model(c: dict) -> None:
    trainable = tuple(n for n in MODEL_NAMES if n not in PARAMETER_FREE)
    _check(c, "model.name", _one_of(*trainable))
    kwargs = _check(c, "model.kwargs", ((lambda v: isinstance(v, dict)), "a mapping of model keywords"))
    allowed = (*GENERATOR_KWARGS, *ACTOR_KWARGS, "image_channels")
    for key in kwargs:
        if key not in allowed:
            raise _fail(f"model.kwargs.{key}", kwargs[key], f"a known keyword: {', '.join(allowed)}")
    widths = kwargs.get("widths")
    if widths is not None and not (isinstance(widths, list) and widths
                                   and all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in widths)):
        raise _fail("model.kwargs.widths", widths, "a list of positive integers")


def _check_networks(c: dict) -> None:
    """The networks' own checks (an unknown output_mode, a frame size the widths do not divide, ...), run by
    building them on the meta device: nothing is allocated, and the mistake is one line before any data is built."""
    try:
        with torch.device("meta"):
            build_networks(c["model"]["name"], c["data"]["image_size"], 2, **c["model"]["kwargs"])
    except (ValueError, TypeError) as e:
        raise ConfigError(f"config model.kwargs: {e}") from None


def _check_data(c: dict) -> None:
    lo, hi = IMAGE_SIZE_RANGE
    size = _check(c, "data.image_size", _int(lo))
    if size > hi or size % 8:
        raise _fail("data.image_size", size, f"a multiple of 8 in [{lo}, {hi}] (the encoders halve it three times)")
    fmt = _lookup(c, "data.format")
    if fmt == "gym":
        window = _lookup(c, "context") + max(_lookup(c, "horizon"), _lookup(c, "test_horizon"))
        for key in ("data.num_train_frames", "data.num_test_frames"):
            _check(c, key, _int(window))
    else:
        _check(c, "data.path", _TEXT)
    if fmt != "built":  # a built dataset's clips are already cut: these only matter for a build
        clip = _lookup(c, "data.clip_length")
        for key in ("horizon", "test_horizon"):
            window = _lookup(c, "context") + _lookup(c, key)
            if clip < window:
                raise ConfigError(f"config data.clip_length={clip}: shorter than the context + {key} window of "
                                  f"{window} frames; no window would fit in a clip")


def _check_init_checkpoint(c: dict) -> None:
    path = _lookup(c, "init_checkpoint")
    if path is None:
        return
    if not isinstance(path, str) or not Path(path).is_file():
        raise _fail("init_checkpoint", path, "null or an existing checkpoint file (checkpoints/ckpt_*.pt)")
    from acvg_rl.training.checkpoint import load_checkpoint_file

    try:  # verified here (hash, weights_only=True) so that a bad file is a config mistake, not a traceback
        state = load_checkpoint_file(path)
    except ValueError as e:
        raise ConfigError(f"config init_checkpoint={path!r}: {_first_line(str(e))}") from None
    if not isinstance(state, dict) or not isinstance(state.get("model"), dict):
        raise ConfigError(f"config init_checkpoint={path!r}: holds no 'model' weights; expected a training "
                          f"checkpoint (checkpoints/ckpt_*.pt)")


def _first_line(text: str) -> str:
    """torch's refusal of a pickled object spans many lines: keep its one informative clause."""
    unpickler = re.search(r"WeightsUnpickler error: (.*?)(?:\. |\n|$)", text)
    if unpickler:
        return f"refused: it cannot be loaded with weights_only=True ({unpickler.group(1)})"
    return text.strip().splitlines()[0] if text.strip() else text
