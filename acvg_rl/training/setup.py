"""The pieces the training recipe assembles: device and precision, the dataset, phase lengths."""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path
from typing import Any

import torch

from acvg_rl.data.dataset import BuildOptions, build_dataset, read_metadata
from acvg_rl.data.errors import DataError
from acvg_rl.data.sources import iter_episodes
from acvg_rl.training.trainer import TrainerConfig


def resolve_device(name: str) -> torch.device:
    """"auto": CUDA (this rank's LOCAL_RANK device) when available, else the CPU."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(name)
    if device.type == "cuda" and device.index is None:
        import os

        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    return device


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX): oneDNN then runs bf16 convolutions
    and matmuls on fast kernels. Without either, bf16 is emulated and many times slower than float32."""
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def resolve_autocast(precision: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype: bf16 where it is fast (CUDA with bf16; CPUs with AVX512-BF16 or AMX), else None.

    Measured in benchmarks/bench_training_step.py (fp32 vs bf16, with and without channels_last).
    """
    if precision == "fp32":
        return None
    if precision == "bf16":
        return torch.bfloat16
    if precision != "auto":
        raise ValueError(f"precision must be auto, fp32 or bf16, got {precision!r}")
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else None
    return torch.bfloat16 if cpu_has_fast_bf16() else None


def trainer_config(cfg: Any, phases: list[str], steps: dict[str, int], device: torch.device,
                   extra_state: dict[str, Any] | None = None) -> TrainerConfig:
    """The train recipe's config (configs/train.yaml, checked by `validate_config`) as the Trainer's."""
    return TrainerConfig(
        phases=phases, steps=steps, context=cfg.context, lr=cfg.optim.lr, actor_lr=cfg.optim.actor_lr,
        betas=tuple(cfg.optim.betas), grad_clip=cfg.optim.grad_clip, lr_schedule=cfg.optim.schedule,
        warmup_steps=cfg.optim.warmup_steps, discriminator_lr=cfg.loss.discriminator_lr, p_l1=cfg.loss.p_l1,
        p_gdl=cfg.loss.p_gdl, p_action=cfg.loss.p_action, flow_weight=cfg.loss.flow_weight,
        gdl_weight=cfg.loss.gdl_weight,
        adversarial=cfg.loss.adversarial, adversarial_weight=cfg.loss.adversarial_weight,
        feature_matching_weight=cfg.loss.feature_matching_weight, kl_weight=cfg.loss.kl_weight, margin=cfg.loss.margin,
        margin_skips_generator=cfg.loss.margin_skips_generator, loss_reduction=cfg.loss.reduction,
        step_weighting=cfg.loss.step_weighting, input_action_noise=cfg.loss.input_action_noise,
        input_action_noise_share=cfg.loss.input_action_noise_share, input_action_noise_on=cfg.loss.input_action_noise_on,
        teacher_forcing=cfg.teacher_forcing, separate_gradients=cfg.loss.separate_gradients,
        actor_through_generator=cfg.loss.actor_through_generator,
        checkpoint_every=cfg.checkpoint_every, keep_checkpoints=cfg.keep_checkpoints, log_every=cfg.log_every,
        health_every=cfg.health_every,
        autocast_dtype=resolve_autocast(cfg.precision, device), extra_state=extra_state or {},
    )


def build_options(data_cfg: Any, context: int, horizon: int, test_horizon: int) -> BuildOptions:
    return BuildOptions(image_size=int(data_cfg.image_size), clip_length=int(data_cfg.clip_length),
                        clip_gap=int(data_cfg.clip_gap), frame_stride=int(data_cfg.frame_stride),
                        train_window=context + horizon, test_window=context + test_horizon)


def prepare_dataset(data_cfg: Any, options: BuildOptions, seed: int = 0, progress: bool = True) -> Path:
    """The built dataset folder for `data_cfg`, building it first if it is not there yet (once: later
    runs load it in seconds)."""
    root = Path(data_cfg.dataset_dir)
    if data_cfg.format != "built" and not (root / "metadata.json").exists():
        kwargs, total = {}, None
        if data_cfg.format == "gym":
            n_train, n_test, length = int(data_cfg.num_train_frames), int(data_cfg.num_test_frames), 500
            kwargs = dict(num_train_frames=n_train, num_test_frames=n_test, image_size=options.image_size,
                          seed=seed, episode_length=length)
            total = math.ceil(n_train / length) + math.ceil(n_test / length)
        episodes = iter_episodes(data_cfg.format, str(data_cfg.path), **kwargs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore" if not progress else "default")
            # exist_ok: a job started beside this one may have built it while this one waited for the lock
            build_dataset(episodes, root, options, exist_ok=True, progress=progress, total=total)
    metadata = read_metadata(root)
    if metadata["image_size"] != [options.image_size, options.image_size]:
        raise DataError(f"{root}: built at {metadata['image_size']}, but data.image_size is {options.image_size}")
    built = metadata.get("options", {})
    differ = {k: (built[k], v) for k, v in dataclasses.asdict(options).items() if k in built and built[k] != v}
    if differ:  # reused as built: its clips are cut for the other options (e.g. a last short clip kept or not)
        said = ", ".join(f"{k}={new} (built with {old})" for k, (old, new) in differ.items())
        warnings.warn(f"{root} was built with other options than this job's: {said}; reusing it as built. "
                      "For a build of this job's own, set data.dataset_dir to another folder.", stacklevel=2)
    return root


EPOCH_UNITS = ("windows", "clips")


def phase_steps(phases_cfg: Any, names: list[str], num_train_frames: int, window: int, batch_size: int,
                world_size: int, num_train_clips: int | None = None, epoch_unit: str = "windows") -> dict[str, int]:
    """Iterations of each phase: `iterations`, or `epochs` passes over the training data, split over
    batch_size * world_size per step. epoch_unit "windows": one epoch = num_train_frames / window windows
    (every frame seen about once); "clips": one epoch = one window per clip (the official code's epoch,
    about 3x shorter with 50-frame clips and 15-frame windows)."""
    if epoch_unit not in EPOCH_UNITS:
        raise ValueError(f"epoch_unit must be one of {EPOCH_UNITS}, got {epoch_unit!r}")
    steps = {}
    samples = num_train_frames / window if epoch_unit == "windows" else int(num_train_clips or 0)
    per_epoch = max(1, math.ceil(samples / (batch_size * world_size)))
    for name in names:
        p = phases_cfg[name]
        if p.get("iterations") is not None:
            steps[name] = int(p["iterations"])
        elif p.get("epochs") is not None:
            steps[name] = int(math.ceil(float(p["epochs"]) * per_epoch))
        else:
            raise ValueError(f"phases.{name}: set iterations or epochs")
    return steps
