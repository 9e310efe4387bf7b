"""The ACVG objective of one phase: roll the world model out over a window and weigh its losses."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torchrl.objectives import LossModule

from acvg_rl.method.action_loss import ActionLoss
from acvg_rl.method.adversarial_loss import DISCRIMINATOR_KEYS, AdversarialLoss
from acvg_rl.method.phases import Phase
from acvg_rl.method.reconstruction_loss import ReconstructionLoss

NOISE_READERS = ("model", "generator")  # who reads the training noise on the actions: everything, the generator


class ACVGObjective(LossModule):
    """beta * (L_rec_x + L_rec_o + L_adv) + gamma * L_rec_a on a [B, K+T] window (eq. loss_ln_expand).

    A TorchRL loss module: it reads a window tensordict (keys through `set_keys(frame=..., flow=...,
    action=...)`) and returns a TensorDict whose "loss_*" entries sum to the world model's objective
    (loss_frame, loss_frame_gdl, loss_flow, loss_flow_gdl, loss_kl, loss_action, loss_adversarial,
    loss_feature_matching, those the phase has), so a plain TorchRL loop works:

        losses = objective(batch)
        sum(v for k, v in losses.items() if k.startswith("loss_")).backward()   # the world model's
        losses["discriminator_loss"].backward()                                 # the discriminator's

    Where the adversarial term is on, the discriminator's entries are apart and not "loss_*":
    discriminator_loss (what its optimizer steps on) and its detached halves discriminator_loss_real /
    discriminator_loss_fake (the inputs of `margin_rule`). loss_adversarial reaches only the generator and
    discriminator_loss only the discriminator. MCNet's margin rule, which may drop loss_adversarial or skip
    the discriminator's update, is the trainer's (`acvg_rl.training.trainer`).

    The first `context_length` frames are the observed context; the world model predicts the rest
    with the phase's action mode. In phases that train the generator, `teacher_forcing` is the probability
    that a predicted step is fed the true action a_t instead (1: teacher forcing; in between: scheduled
    sampling; 0: the paper's rule), drawn per window and step from torch's global RNG.
    `separate_gradients` isolates the actor in the dual phase (ACVGWorldModel.rollout's isolate_actor): frame
    losses train the generator, the action loss the actor, as the official code's two tapes.
    `world_model` may be a DistributedDataParallel wrapper of one (its call runs the rollout).
    `input_action_noise` s > 0 adds N(0, s) to every action the model reads (the context's, and the true ones
    teacher forcing gives; in a share `input_action_noise_share` of the windows, drawn per window), while the
    action loss's targets stay clean: the actor learns to predict clean
    actions from noisy ones, the generator to rely on its frames where the actions mislead.
    `input_action_noise_on="generator"` puts that noise on the generator's inputs only: the actor reads the
    clean actions (ACVGWorldModel.rollout's actor_actions), so it is trained as without the noise.
    `actor_through_generator=False` (the default) isolates it in the actor phase: the frozen generator runs
    on detached inputs (no graph is kept), so the action loss reaches the actor through its own recurrence
    only, not back through the imagined frames; a step costs about the generator's forward pass (as the
    official actor phase, whose generator is not on the actor's tape). True also sends it back through the
    imagined frames, where the closed loop's gradients can explode (docs/experiments.md, "Ninth round").
    A stochastic generator (`Generator(stochastic_channels=z)`) draws its latents from the posterior given the
    true future frames in the phases that train it, and loss_kl = `kl_weight` * KL(posterior || prior) (summed
    over the latent's entries, reduced over the steps as the reconstruction terms) pulls its prior to them.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the window's frames x_t, flow maps o_t and actions a_t (all [B, K+T, ...])."""

        frame: NestedKey = "frame"
        flow: NestedKey = "flow"
        action: NestedKey = "action"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    world_model: nn.Module

    def __init__(self, world_model: nn.Module, phase: Phase, context_length: int, *,
                 reconstruction: ReconstructionLoss | None = None, action: ActionLoss | None = None,
                 adversarial: AdversarialLoss | None = None, teacher_forcing: float = 0.0,
                 separate_gradients: bool = False, actor_through_generator: bool = False,
                 input_action_noise: float = 0.0, input_action_noise_share: float = 1.0,
                 input_action_noise_on: str = "model", kl_weight: float = 1e-4) -> None:
        super().__init__()
        if not kl_weight >= 0.0:
            raise ValueError(f"kl_weight is a weight >= 0, got {kl_weight}")
        self.kl_weight = float(kl_weight)
        if not 0.0 <= teacher_forcing <= 1.0:
            raise ValueError(f"teacher_forcing is a probability in [0, 1], got {teacher_forcing}")
        if not input_action_noise >= 0.0:
            raise ValueError(f"input_action_noise is a standard deviation >= 0, got {input_action_noise}")
        if not 0.0 <= input_action_noise_share <= 1.0:
            raise ValueError(f"input_action_noise_share is a probability in [0, 1], got {input_action_noise_share}")
        if input_action_noise_on not in NOISE_READERS:
            raise ValueError(f"input_action_noise_on must be one of {NOISE_READERS}, got {input_action_noise_on!r}")
        self.input_action_noise = float(input_action_noise)
        self.input_action_noise_on = input_action_noise_on
        self.input_action_noise_share = float(input_action_noise_share)
        self.world_model, self.phase, self.context_length = world_model, phase, context_length
        self.teacher_forcing, self.separate_gradients = float(teacher_forcing), bool(separate_gradients)
        self.actor_through_generator = bool(actor_through_generator)
        self.reconstruction = reconstruction or ReconstructionLoss()
        self.action = action or ActionLoss()
        self.adversarial = adversarial if phase.adversarial else None

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # no value estimator

    @property
    def _model(self) -> nn.Module:
        return self.world_model.module if isinstance(self.world_model, DistributedDataParallel) else self.world_model

    @property
    def _has_actor(self) -> bool:
        return getattr(self._model, "has_actor", False)

    @property
    def _posterior(self) -> bool:
        """Whether the rollout draws a stochastic generator's latents from its posterior (phases training it)."""
        generator = getattr(self._model, "generator", None)
        return bool(getattr(generator, "stochastic", False)) and self.phase.train_generator

    @property
    def in_keys(self) -> list[NestedKey]:
        k = self.tensor_keys
        return [k.frame, k.flow, k.action]

    @in_keys.setter
    def in_keys(self, value) -> None:  # TensorDictModuleBase assigns it; the keys come from set_keys
        pass

    @property
    def out_keys(self) -> list[str]:
        """The entries `forward` returns in this phase: the loss_* terms, then the discriminator's."""
        keys = []
        if self.phase.beta:
            keys += ["loss_frame", "loss_frame_gdl", "loss_flow", "loss_flow_gdl"]
            keys += ["loss_kl"] if self._posterior else []
        if self.phase.gamma and self._has_actor:
            keys.append("loss_action")
        if self.phase.beta and self.adversarial is not None:
            keys += ["loss_adversarial"] + (["loss_feature_matching"] if self.adversarial.feature_matching else [])
            keys += list(DISCRIMINATOR_KEYS)
        return keys

    @out_keys.setter
    def out_keys(self, value) -> None:
        pass

    def predict(self, window: TensorDictBase) -> TensorDict:
        """Split `window` into context and future; returns a [B] tensordict with the true future
        ("frame", "flow", "action": [B, T, ...]), "context" ([B, K]) and the rollout under "pred" ([B, T])."""
        k, keys = self.context_length, self.tensor_keys
        names = {"frame": keys.frame, "flow": keys.flow, "action": keys.action}
        full = TensorDict({name: window.get(key) for name, key in names.items()}, batch_size=window.shape[:2])
        context, future = full[:, :k], full[:, k:]
        horizon = future.shape[1]
        mask = None
        if self.teacher_forcing > 0 and self.phase.train_generator:
            mask = torch.rand(window.shape[0], horizon, device=window.device) < self.teacher_forcing
        isolate = self.phase.train_actor and (
            (self.separate_gradients and self.phase.train_generator)
            or (not self.actor_through_generator and not self.phase.train_generator))
        given = future.get("action") if mask is not None else None
        read = context
        if self.input_action_noise > 0:  # what the model reads is noisy; the targets (`td` below) stay clean
            b = window.shape[0]  # the noisy windows: a share of the batch, drawn per window
            sigma = self.input_action_noise * (torch.rand(b, 1, 1, device=window.device) < self.input_action_noise_share)
            read = context.clone(False)
            read.set("action", context.get("action") + sigma * torch.randn_like(context.get("action")))
            if given is not None:
                given = given + sigma * torch.randn_like(given)
        clean_for_actor = {}
        if read is not context and self.input_action_noise_on == "generator" and self._has_actor:
            clean_for_actor["actor_actions"] = full.get("action")
        posterior = {"future_frames": future.get("frame")} if self._posterior else {}
        pred = self.world_model(read, horizon, action_mode=self.phase.action_mode,  # forward = rollout
                                future_actions=given,
                                teacher_mask=mask, isolate_actor=isolate, **posterior, **clean_for_actor)
        td = TensorDict({name: future.get(name) for name in names}, batch_size=window.shape[:1])
        td.set("context", context)
        td.set("pred", pred)
        return td

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """A [B, K+T] window (or the output of `predict`) -> the phase's weighted terms (see the class)."""
        td = self.predict(tensordict) if "pred" not in tensordict.keys() else tensordict
        losses = {}
        if self.phase.beta:
            for key, value in self.reconstruction(td).items():
                losses[key] = self.phase.beta * value
            if "kl" in td.get("pred").keys():  # [B, T] -> over the steps as the reconstruction terms, then the batch
                kl = td.get("pred").get("kl")
                per_window = kl.sum(1) if self.reconstruction.reduction == "sum" else kl.mean(1)
                losses["loss_kl"] = self.phase.beta * self.kl_weight * per_window.mean()
        # loss_action before loss_adversarial: the loss_* entries in this order sum to exactly the trainer's
        # total (the likelihood terms, then the adversarial one).
        if self.phase.gamma and self._has_actor:
            losses["loss_action"] = self.phase.gamma * self.action(td)["loss_action"]
        if self.phase.beta and self.adversarial is not None:
            adv = self.adversarial(td)
            losses["loss_adversarial"] = self.phase.beta * adv["loss_adversarial"]
            if "loss_feature_matching" in adv.keys():
                losses["loss_feature_matching"] = self.phase.beta * adv["loss_feature_matching"]
            for key in DISCRIMINATOR_KEYS:
                losses[key] = adv[key]
        return TensorDict(losses, batch_size=[])
