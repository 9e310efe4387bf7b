"""The training loop over the three phases: selective freezing, checkpoints, resume, data parallelism."""

from __future__ import annotations

import contextlib
import hashlib
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn
from tqdm.auto import tqdm

from acvg_rl.evaluation.health import gradient_norms, network_health
from acvg_rl.method.action_loss import ActionLoss
from acvg_rl.method.adversarial_loss import DISCRIMINATOR_KEYS, AdversarialLoss, margin_rule
from acvg_rl.method.objective import ACVGObjective
from acvg_rl.method.phases import PHASES, configure_trainable
from acvg_rl.method.reconstruction_loss import ReconstructionLoss
from acvg_rl.training import distributed as D
from acvg_rl.training.checkpoint import load_latest_checkpoint, save_checkpoint, save_named_checkpoint

#: The likelihood terms of the generator's (and actor's) objective: its loss_* terms but loss_adversarial,
#: which the margin rule may drop. The discriminator's entries (DISCRIMINATOR_KEYS) are not loss_*.
MODEL_TERMS = ("loss_frame", "loss_frame_gdl", "loss_flow", "loss_flow_gdl", "loss_kl", "loss_action")


LR_SCHEDULES = ("constant", "cosine")


def phase_value(value: float | dict[str, float], phase: str) -> float:
    """A setting given once or per phase name ({generator: 1.0, dual: 0.5}; a phase not named gets 0)."""
    if isinstance(value, dict) or hasattr(value, "items"):
        return float(value.get(phase, 0.0))
    return float(value)


def lr_factor(step: int, total: int, schedule: str = "constant", warmup: int = 0, min_ratio: float = 0.05) -> float:
    """The learning-rate multiplier at `step` (0-based) of a phase of `total` steps: a linear warm-up over
    `warmup` steps, then constant or a cosine decay to `min_ratio`. A pure function of the step, so a resumed
    run gets the same rates as an uninterrupted one."""
    if schedule not in LR_SCHEDULES:
        raise ValueError(f"lr schedule must be one of {LR_SCHEDULES}, got {schedule!r}")
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    if schedule == "constant":
        return 1.0
    progress = (step - warmup) / max(1, total - warmup)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


class TrainingDiverged(RuntimeError):
    """A loss became NaN or infinite; the last good checkpoint is kept."""


@dataclass
class TrainerConfig:
    """What the loop needs to know (the recipe fills it from the hydra config)."""

    phases: list[str]
    steps: dict[str, int]
    context: int = 5
    lr: float = 1e-4
    betas: tuple[float, float] = (0.5, 0.999)
    grad_clip: float | None = None
    lr_schedule: str = "constant"  # constant | cosine (per phase, to lr_min_ratio * lr)
    warmup_steps: int = 0          # linear warm-up at each phase's start
    lr_min_ratio: float = 0.05
    discriminator_lr: float | None = None
    actor_lr: float | None = None  # the actor's optimizer (actor and dual phases); None: lr
    p_l1: int = 1
    p_gdl: int = 1
    p_action: int = 2
    flow_weight: float = 1.0
    gdl_weight: float = 1.0          # the gradient-difference terms (frames and flows) against the L1 terms
    adversarial: bool = True
    adversarial_weight: float = 1e-4
    feature_matching_weight: float = 0.0  # the discriminator's feature-matching term (0: off)
    kl_weight: float = 1e-4        # a stochastic generator's KL(posterior || prior) term
    margin: float = 0.3
    margin_skips_generator: bool = False  # official: a blocked adversarial term skips the whole model update
    loss_reduction: str = "sum"    # sum over the T steps (paper) | mean (official code)
    step_weighting: str = "uniform"  # uniform (paper) | inverse_error: each step by 1 / its error (log-error gradient)
    input_action_noise: float = 0.0  # std of N(0, s) on the actions the model reads; the action targets stay clean
    input_action_noise_share: float = 1.0  # the share of windows whose actions get that noise (drawn per window)
    input_action_noise_on: str = "model"   # model: generator and actor read the noise | generator: only it does
    # probability that a predicted step gets the true a_t while the generator trains: one value, or per phase
    teacher_forcing: float | dict[str, float] = 0.0
    separate_gradients: bool = False  # dual phase: frame losses -> generator only, action loss -> actor only
    actor_through_generator: bool = False  # actor phase: False = the action loss reaches the actor only
    checkpoint_every: int = 500
    keep_checkpoints: int = 3
    log_every: int = 20
    health_every: int = 0          # steps between network-health measures in the logs (0: never)
    autocast_dtype: torch.dtype | None = None
    progress: bool = True
    extra_state: dict[str, Any] = field(default_factory=dict)  # saved in every checkpoint (e.g. the config)


class Trainer:
    """Runs the configured phases in order, from wherever the latest checkpoint left off.

    `sample` returns one [B, K+T] training window batch (this rank's). Only rank 0 writes checkpoints
    and logs; every rank's RNG state is checkpointed so that a resumed run draws the windows an
    uninterrupted one would have. Under torchrun each phase trains the world model and the discriminator
    through DistributedDataParallel wrappers (`distributed.data_parallel`); checkpoints hold the networks'
    own state dicts.
    """

    def __init__(self, world_model: nn.Module, discriminator: nn.Module | None, sample: Callable[[], TensorDict],
                 config: TrainerConfig, checkpoint_dir: str | Path, logger=None, dist: D.DistInfo = D.DistInfo(),
                 device: torch.device = torch.device("cpu")) -> None:
        self.world_model, self.discriminator, self.sample = world_model, discriminator, sample
        self.config, self.checkpoint_dir, self.logger, self.dist, self.device = config, Path(checkpoint_dir), logger, dist, device
        self.phase_index, self.step, self.global_step = 0, 0, 0
        self.optimizers: dict[str, torch.optim.Optimizer] = {}
        self._pending_optimizers: dict[str, Any] | None = None  # optimizer states of a resumed phase
        self.last_checkpoint: Path | None = None
        self.history: list[dict[str, float]] = []  # logged rows, for the summary
        self._replicas: list[nn.Module] = []  # this phase's DistributedDataParallel wrappers (torchrun)

    # --- state -------------------------------------------------------------------------------
    @property
    def phase(self) -> str:
        return self.config.phases[self.phase_index]

    @property
    def finished(self) -> bool:
        return self.phase_index >= len(self.config.phases)

    def fingerprint(self) -> str:
        """A hash of this replica's weights: data-parallel replicas must agree bit for bit."""
        h = hashlib.sha256()
        for module in (self.world_model, self.discriminator):
            for v in (module.state_dict().values() if module is not None else []):
                h.update(v.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
        return h.hexdigest()

    def state_dict(self) -> dict[str, Any]:
        # Rank 0's buffers everywhere, as the next DDP forward would make them (each replica's last forward
        # updated its BatchNorm statistics on its own batch).
        D.broadcast_buffers(self.world_model, self.dist)
        D.broadcast_buffers(self.discriminator, self.dist)
        rng = D.gather_objects(torch.get_rng_state(), self.dist)
        fingerprints = D.gather_objects(self.fingerprint(), self.dist)
        if len(set(fingerprints)) > 1:
            raise RuntimeError(f"data-parallel replicas diverged at step {self.global_step}: {fingerprints}")
        return {
            "model": self.world_model.state_dict(),
            "discriminator": self.discriminator.state_dict() if self.discriminator is not None else {},
            "optimizers": {k: v.state_dict() for k, v in self.optimizers.items()},
            "phase": self.phase if not self.finished else "done",
            "step": self.step,
            "global_step": self.global_step,
            "rng": rng,
            "replica_fingerprints": fingerprints,
            "world_size": self.dist.world_size,
            **self.config.extra_state,
        }

    def resume(self) -> bool:
        """Load the latest valid checkpoint, if any (a corrupted newest one falls back to the previous)."""
        found = load_latest_checkpoint(self.checkpoint_dir)
        if found is None:
            return False
        state, path = found
        self.world_model.load_state_dict(state["model"])
        if self.discriminator is not None and state["discriminator"]:
            self.discriminator.load_state_dict(state["discriminator"])
        phases = self.config.phases
        if state["phase"] != "done" and state["phase"] not in phases:
            raise ValueError(f"{path}: saved in phase {state['phase']!r}, which this run ({phases}) does not have")
        self.phase_index = phases.index(state["phase"]) if state["phase"] != "done" else len(phases)
        self.step, self.global_step = state["step"], state["global_step"]
        rng = state["rng"]
        if len(rng) == self.dist.world_size:
            torch.set_rng_state(rng[self.dist.rank])
        else:
            warnings.warn(f"{path} was written by {len(rng)} processes, this run has {self.dist.world_size}: "
                          f"the sampled windows will differ from an uninterrupted run", stacklevel=2)
        self._pending_optimizers = state["optimizers"]
        self.last_checkpoint = path
        return True

    def checkpoint(self, phase_end: str | None = None) -> None:
        state = self.state_dict()  # collective (RNG states of all ranks)
        if self.dist.is_main:
            self.last_checkpoint = save_checkpoint(self.checkpoint_dir, state, keep=self.config.keep_checkpoints)
            if phase_end is not None:  # kept whatever `keep`: the next phase can start from it alone
                save_named_checkpoint(self.checkpoint_dir / f"end_of_{phase_end}.pt", state)
        D.barrier(self.dist)

    # --- one phase ---------------------------------------------------------------------------
    def _setup_phase(self) -> tuple[ACVGObjective, dict[str, list[nn.Parameter]]]:
        c, phase = self.config, PHASES[self.phase]
        params = configure_trainable(self.world_model, phase)
        use_adv = c.adversarial and phase.adversarial and self.discriminator is not None
        if use_adv:
            self.discriminator.train()
        # Under torchrun, DistributedDataParallel wrappers built after the phase's freezing (each records the
        # parameters that require a gradient): the world model's (its call is the rollout) and, apart, the
        # discriminator's, whose backward pass is its own loss's and which the margin rule may skip.
        self._release_replicas()
        world_model = D.data_parallel(self.world_model, self.dist, self.device)
        discriminator = D.data_parallel(self.discriminator, self.dist, self.device) if use_adv else None
        self._replicas = [m for m in (world_model, discriminator) if m is not None]
        lrs = {"actor": c.actor_lr or c.lr}
        self.optimizers = {name: torch.optim.Adam(ps, lr=lrs.get(name, c.lr), betas=c.betas)
                           for name, ps in params.items() if ps}
        if use_adv:
            params["discriminator"] = list(self.discriminator.parameters())
            self.optimizers["discriminator"] = torch.optim.Adam(
                params["discriminator"], lr=c.discriminator_lr or c.lr, betas=c.betas)
        pending = self._pending_optimizers
        if pending:
            for name, opt in self.optimizers.items():
                if name in pending:
                    opt.load_state_dict(pending[name])
            self._pending_optimizers = None
        objective = ACVGObjective(
            world_model, phase, c.context,
            reconstruction=ReconstructionLoss(p_l1=c.p_l1, p_gdl=c.p_gdl, weight_flow=c.flow_weight,
                                              weight_gdl=c.gdl_weight, reduction=c.loss_reduction,
                                              step_weighting=c.step_weighting),
            action=ActionLoss(p=c.p_action, reduction=c.loss_reduction),
            adversarial=AdversarialLoss(discriminator, weight=c.adversarial_weight, margin=c.margin,
                                        feature_matching=c.feature_matching_weight) if use_adv else None,
            teacher_forcing=phase_value(c.teacher_forcing, self.phase), separate_gradients=c.separate_gradients,
            actor_through_generator=c.actor_through_generator, input_action_noise=c.input_action_noise,
            input_action_noise_share=c.input_action_noise_share, input_action_noise_on=c.input_action_noise_on,
            kl_weight=c.kl_weight,
        )
        for opt in self.optimizers.values():
            for group in opt.param_groups:
                group.setdefault("base_lr", group["lr"])
        return objective, params

    def _release_replicas(self) -> None:
        """Retire the last phase's DistributedDataParallel wrappers (their gradient hooks go with them)."""
        for module in self._replicas:
            D.release(module)
        self._replicas = []

    def train_step(self, objective: ACVGObjective, params: dict[str, list[nn.Parameter]]) -> dict[str, float]:
        """One optimisation step on one batch; returns the rank-averaged loss values."""
        c = self.config
        batch = self.sample().to(self.device)
        autocast = (torch.autocast(self.device.type, dtype=c.autocast_dtype) if c.autocast_dtype is not None
                    else contextlib.nullcontext())
        with autocast:
            losses = objective(batch)
        values = D.average_scalars({k: float(v.detach()) for k, v in losses.items()}, self.dist)
        bad = [k for k, v in values.items() if not math.isfinite(v)]
        if bad:
            where = f"the last good checkpoint is {self.last_checkpoint}" if self.last_checkpoint else "no checkpoint was written yet"
            raise TrainingDiverged(f"phase {self.phase}, step {self.step}: {', '.join(bad)} is not finite; "
                                   f"stopping ({where}). Try a lower optim.lr or optim.grad_clip.")
        update_d = update_g = True
        adversarial = "discriminator_loss" in losses
        if adversarial:
            update_d, update_g = margin_rule(values["discriminator_loss_real"], values["discriminator_loss_fake"],
                                             c.margin)
        # The objective's loss_* terms, the likelihood ones first: their plain sum, less loss_adversarial
        # where the margin rule blocks the generator's adversarial update.
        total = sum(v for k, v in losses.items() if k.startswith("loss_") and (update_g or k != "loss_adversarial"))
        skip_model = not update_g and c.margin_skips_generator
        for opt in self.optimizers.values():
            opt.zero_grad(set_to_none=True)
        total.backward()  # under torchrun the world model's gradients come out averaged over the replicas
        health = c.health_every and (self.step + 1) % c.health_every == 0 and self.dist.is_main
        if health:
            values.update({f"health/{k}": v for k, v in gradient_norms(self.world_model).items()})
        if adversarial and update_d:
            # Only its own loss moves the discriminator (loss_adversarial runs it on detached weights).
            losses["discriminator_loss"].backward()
        factor = lr_factor(self.step, c.steps[self.phase], c.lr_schedule, c.warmup_steps, c.lr_min_ratio)
        for name, opt in self.optimizers.items():
            if name == "discriminator" and not update_d:
                continue
            if name != "discriminator" and skip_model:
                continue
            for group in opt.param_groups:
                group["lr"] = group["base_lr"] * factor
            if c.grad_clip:
                torch.nn.utils.clip_grad_norm_(params[name], c.grad_clip)
            opt.step()
        if health:
            context = batch[:, :c.context].select("frame", "flow", "action")
            measures = network_health(self.world_model, context, batch.shape[1] - c.context)
            values.update({f"health/{k}": v for k, v in measures.items()})
        values["loss_model"] = sum(values[k] for k in MODEL_TERMS if k in values)
        values["update_discriminator"], values["update_generator"] = float(update_d), float(update_g)
        return values

    def run(self) -> None:
        """Train every remaining phase to its configured length."""
        c = self.config
        while not self.finished:
            n = c.steps[self.phase]
            objective, params = self._setup_phase()
            bar = tqdm(total=n, initial=self.step, desc=f"phase {self.phase_index + 1}/{len(c.phases)} {self.phase}",
                       disable=not (c.progress and self.dist.is_main), dynamic_ncols=True)
            tic = time.perf_counter()
            while self.step < n:
                values = self.train_step(objective, params)
                self.step += 1
                self.global_step += 1
                bar.update(1)
                if self.step % c.log_every == 0 or self.step == n:
                    elapsed = time.perf_counter() - tic
                    values["steps_per_second"] = c.log_every / max(elapsed, 1e-9)
                    tic = time.perf_counter()
                    bar.set_postfix({k.replace("_loss", "").replace("loss_", ""): f"{v:.4g}" for k, v in values.items()
                                     if k.startswith("loss_") or k == DISCRIMINATOR_KEYS[0]})
                    self._log(values)
                if self.step % c.checkpoint_every == 0 and self.step < n:
                    self.checkpoint()
            bar.close()
            self.phase_index += 1
            self.step = 0
            self.optimizers = {}  # the next phase starts with fresh optimizers over its own parameters
            self._release_replicas()
            self.checkpoint(phase_end=self.config.phases[self.phase_index - 1])

    def _log(self, values: dict[str, float]) -> None:
        row = {"phase": self.phase, "step": self.step, "global_step": self.global_step, **values}
        self.history.append(row)
        if self.logger is not None and self.dist.is_main:
            for k, v in values.items():
                self.logger.log_scalar(f"{self.phase}/{k}", v, step=self.global_step)
