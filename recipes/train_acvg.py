"""Train ACVG (or a baseline) in the paper's three phases, then evaluate it on the held-out split.

    python recipes/train_acvg.py                                   # embedded data, cpu preset
    python recipes/train_acvg.py preset=paper data=roam data.path=/data/roam   # the paper on real RoAM
    torchrun --nproc_per_node=4 recipes/train_acvg.py preset=paper data=roam data.path=/data/roam

Any config value can be overridden (hydra syntax); see configs/train.yaml.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import get_logger

from acvg_rl.data.dataset import (action_autoregression, action_statistics, make_replay_buffer, read_metadata,
                                  sample_windows)
from acvg_rl.data.transforms import WindowToModelInputs
from acvg_rl.data.errors import DataError
from acvg_rl.evaluation.loading import save_run_model
from acvg_rl.evaluation.study import EvalOptions, run_study
from acvg_rl.method.phases import phases_for
from acvg_rl.models.registry import build_discriminator
from acvg_rl.world_model import ActionConvention, build_world_model
from acvg_rl.reporting.evaluation_report import write_evaluation
from acvg_rl.reporting.summary import format_summary
from acvg_rl.training import distributed as D
from acvg_rl.training.checkpoint import list_checkpoints, load_checkpoint_file
from acvg_rl.training.config_check import ConfigError, validate_config
from acvg_rl.training.setup import build_options, phase_steps, prepare_dataset, resolve_device, trainer_config
from acvg_rl.training.trainer import Trainer, TrainingDiverged


@hydra.main(config_path="../configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        train(cfg)
    except (DataError, ConfigError) as e:  # bad input data or config: one line, no traceback
        raise SystemExit(f"error: {e}") from None


def train(cfg: DictConfig) -> None:
    validate_config(cfg)  # every key's type and range, before anything is built
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    if cfg.num_threads:
        torch.set_num_threads(int(cfg.num_threads))
    device = resolve_device(cfg.device)
    dist = D.init_distributed(device)
    run_dir = Path(cfg.run_dir)
    ckpt_dir = run_dir / "checkpoints"
    if cfg.resume is False and list_checkpoints(ckpt_dir):
        raise SystemExit(f"error: {run_dir} already holds checkpoints; set resume=auto or another run_dir")
    if cfg.resume is True and not list_checkpoints(ckpt_dir):
        raise SystemExit(f"error: resume=true but {ckpt_dir} holds no checkpoint")

    # 1. Data: build once (rank 0), then every rank memory-maps it.
    options = build_options(cfg.data, cfg.context, cfg.horizon, cfg.test_horizon)
    if dist.is_main:
        prepare_dataset(cfg.data, options, seed=cfg.seed)
    D.barrier(dist)
    dataset_dir = Path(cfg.data.dataset_dir)
    metadata = read_metadata(dataset_dir)
    window = cfg.context + cfg.horizon
    # uint8 windows from the memory map; floats and flow maps are made on the training device
    buffer = make_replay_buffer(dataset_dir, "train", batch_size=cfg.batch_size, slice_len=window,
                                action_noise=cfg.data.action_noise, noise_seed=cfg.seed + dist.rank,
                                model_inputs=False)
    to_model_inputs = WindowToModelInputs(window)

    # 2. Model: identical initial weights on every rank, then a different sampling stream per rank.
    torch.manual_seed(cfg.seed)
    image_size, action_dim = metadata["image_size"][0], metadata["action_dim"]
    model_kwargs = OmegaConf.to_container(cfg.model.kwargs, resolve=True)
    world_model = build_world_model(cfg.model.name, image_size, action_dim, **model_kwargs).to(device)
    # what its actions mean (normalizers, the training range): model.pt records it for agents and planners
    world_model.action_convention = ActionConvention.from_actions(
        buffer.storage.get(slice(None)).get("action"), metadata["action_normalizers"] or [1.0] * action_dim)
    statistics = action_statistics(buffer.storage)  # both read actions in units of the training std, if asked
    if getattr(world_model.generator, "action_standardize", False):
        world_model.generator.set_action_statistics(*statistics)
    if getattr(world_model.actor, "standardize", False):
        world_model.actor.set_action_statistics(*statistics)
    if getattr(world_model.actor, "autoregression", 0):  # the actor's linear prior, fitted on the train split
        world_model.actor.set_autoregression(*action_autoregression(buffer.storage, world_model.actor.autoregression))
    discriminator = None
    if cfg.loss.adversarial:
        kind = cfg.loss.discriminator_kind
        disc_kwargs = OmegaConf.to_container(cfg.loss.discriminator if kind == "window" else cfg.loss.patch_discriminator,
                                             resolve=True)
        discriminator = build_discriminator(image_size, num_frames=window, context=cfg.context, kind=kind,
                                            **disc_kwargs).to(device)
    if cfg.init_checkpoint:
        world_model.load_state_dict(load_checkpoint_file(cfg.init_checkpoint)["model"])
    if cfg.channels_last:  # NHWC: oneDNN's fast layout for few-channel convolutions (benchmarks/results.md)
        world_model = world_model.to(memory_format=torch.channels_last)
        if discriminator is not None:
            discriminator = discriminator.to(memory_format=torch.channels_last)
    D.broadcast_parameters(world_model, dist)
    if discriminator is not None:
        D.broadcast_parameters(discriminator, dist)
    torch.manual_seed(cfg.seed + 1 + dist.rank)

    # 3. The three phases (one alone with phases.only), their lengths, and the loop.
    names = [cfg.phases.only] if cfg.phases.only else phases_for(world_model.has_actor)
    train_split = metadata["splits"]["train"]
    steps = phase_steps(cfg.phases, names, train_split["frames"], window, cfg.batch_size, dist.world_size,
                        num_train_clips=train_split["clips"], epoch_unit=cfg.phases.epoch_unit)
    resolved = OmegaConf.to_yaml(cfg, resolve=True)
    config = trainer_config(cfg, names, steps, device, extra_state={"config": resolved})
    logger = None
    if dist.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.yaml").write_text(resolved)
        logger = get_logger(cfg.logger.backend, logger_name=str(run_dir), experiment_name="logs")
    sample = lambda: to_model_inputs(sample_windows(buffer).to(device))  # noqa: E731
    trainer = Trainer(world_model, discriminator, sample, config, ckpt_dir, logger=logger, dist=dist, device=device)
    if cfg.resume and trainer.resume() and dist.is_main:
        print(f"resumed from {trainer.last_checkpoint} (phase {trainer.phase if not trainer.finished else 'done'}, "
              f"step {trainer.step})")
    tic = time.perf_counter()
    try:
        trainer.run()
    except TrainingDiverged as e:
        D.shutdown(dist)
        raise SystemExit(f"error: {e}") from None
    train_seconds = time.perf_counter() - tic
    if dist.is_main:
        save_run_model(run_dir / "model.pt", world_model, cfg.model.name, image_size, action_dim, model_kwargs)

    # 4. Held-out evaluation (acvg_rl.evaluation.study, shared with recipes/evaluate.py): the model and the
    # copy-last / linear references, the action-effect measure, the two ablations, figures and a recording.
    if dist.is_main and cfg.eval.enabled:
        models = {cfg.model.name: world_model}
        for ref in cfg.eval.references:
            models[ref] = build_world_model(ref, image_size, action_dim).to(device)
        eval_options = EvalOptions.from_config(cfg.eval, cfg.context, cfg.test_horizon,
                                          keep_examples=cfg.record.num_clips if cfg.record.enabled else 1)
        report, examples = run_study(models, dataset_dir, eval_options, device)
        report = {"model": cfg.model.name, "train_seconds": train_seconds, "steps": steps, **report}
        write_evaluation(report, examples, run_dir, record=cfg.record.enabled,
                         qualitative_steps=cfg.eval.qualitative_steps)
        print(format_summary(report, run_dir, trainer.history))
    D.shutdown(dist)


if __name__ == "__main__":
    main()
