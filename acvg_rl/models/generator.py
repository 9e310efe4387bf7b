"""The motion-content frame generator of ACVG (and, by configuration, of ACPNet and VANet).

MCNet is its own network (acvg_rl/models/mcnet.py).

One step t: (x_t, o_t, a_t, state) -> (x~_{t+1}, chi~_{t+1}, new state), as in the paper's section 2.1 and
the official TF2 code (src/acpnet.py `Generator`, `motion_enc`, `content_enc`, `combination_layer`,
`res_comb_layer`, `decoder`):

  motion path   o_t -> conv stack (skips) -> pool -> [., a_t tiled]  -> ConvLSTM -> f~_t
  content path  x_t -> the same conv stack (skips) -> pool -> x^_t
  combination   chi~_{t+1} = F+([x^_t, f~_t])            (the latent the actor reads)
  skip fusion   per scale: convs over [content skip, motion skip]
  decoder       upsample chi~_{t+1}, add the fused skips, concat x_t, 1x1 conv, tanh -> x~_{t+1}

Only the ConvLSTM carries state; the content path and decoder are feed-forward.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from acvg_rl.models.blocks import (COMPOSED_WARP_STATE, CONV_INITS, Combination, ConvEncoder, Decoder, SkipFusion,
                                   channels_innermost, compose_warp, encoders_groupable, run_grouped_encoders,
                                   kaiming_init_, tile_action)
from acvg_rl.models.blocks import set_action_statistics as _set_action_statistics
from acvg_rl.models.conv_lstm import ConvLSTM

ACTION_JOINS = ("bottleneck", "input")
ACTION_PATHS = ("motion", "content", "none")


class FramePredictor(nn.Module):
    """Interface of every one-step frame predictor (learned generators and parameter-free references).

    Subclasses set `image_size`, `image_channels`, `action_dim`, `action_conditioned`, `latent_shape`
    (None when there is no latent) and implement `state_names`, `init_state` and `step`.
    """

    image_size: int
    image_channels: int
    action_dim: int
    action_conditioned: bool
    latent_shape: tuple[int, int, int] | None

    @property
    def state_names(self) -> tuple[str, ...]:
        raise NotImplementedError

    def init_state(self, batch: int, device=None, dtype=None) -> tuple[torch.Tensor, ...]:
        raise NotImplementedError

    def step(
        self, frame: torch.Tensor, flow: torch.Tensor, action: torch.Tensor, state: tuple[torch.Tensor, ...]
    ) -> tuple[torch.Tensor, torch.Tensor | None, tuple[torch.Tensor, ...]]:
        """[B, 3, H, W], [B, 3, H, W], [B, m], state -> (x~_{t+1} [B, 3, H, W], chi~_{t+1} or None, state)."""
        raise NotImplementedError

    def observe(self, frame: torch.Tensor, flow: torch.Tensor, action: torch.Tensor,
                state: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
        """Advance the state over a context step whose prediction is not needed (same state as `step`)."""
        return self.step(frame, flow, action, state)[2]

    #: whether `step` samples a latent variable from a prior (then `step_with_target` is its training step)
    stochastic: bool = False

    def step_with_target(self, frame: torch.Tensor, flow: torch.Tensor, action: torch.Tensor,
                         state: tuple[torch.Tensor, ...], target: torch.Tensor):
        """A stochastic predictor's training step, its latent drawn from the posterior given the true
        x_{t+1}: -> (x~_{t+1}, chi~_{t+1}, state, KL [B])."""
        raise ValueError(f"{type(self).__name__} is not stochastic: it has no posterior step")

    def forward(self, frame: torch.Tensor, flow: torch.Tensor, action: torch.Tensor, *state: torch.Tensor,
                target: torch.Tensor | None = None):
        """Flat, tensordict-friendly step; any leading batch dims.

        -> (x~_{t+1}, chi~_{t+1}, *state) or (x~_{t+1}, *state) when latent_shape is None; with `target`
        (the true x_{t+1}, stochastic generators only: `step_with_target`) the KL [*] is appended.
        """
        lead = frame.shape[:-3]
        flat = lambda x, n: x.reshape(-1, *x.shape[x.dim() - n:])  # noqa: E731
        frame, flow, action = flat(frame, 3), flat(flow, 3), flat(action, 1)
        state = tuple(flat(s, s.dim() - len(lead)) for s in state)
        if target is None:
            nxt, latent, new_state = self.step(frame, flow, action, state)
        else:
            nxt, latent, new_state, kl = self.step_with_target(frame, flow, action, state, flat(target, 3))
        unflat = lambda x: x.reshape(*lead, *x.shape[1:])  # noqa: E731
        out = (unflat(nxt),) + ((unflat(latent),) if latent is not None else ())
        out += tuple(unflat(s) for s in new_state)
        return out if target is None else out + (unflat(kl),)

    def td_module(self, state_key: str = "generator") -> TensorDictModule:
        """TensorDictModule: ["frame", "flow", "action", (state_key, name)...] ->
        [("next", "frame"), ("next", "latent") if any, ("next", state_key, name)...]."""
        names = self.state_names
        out = [("next", "frame")] + ([("next", "latent")] if self.latent_shape is not None else [])
        return TensorDictModule(
            self,
            in_keys=["frame", "flow", "action", *[(state_key, n) for n in names]],
            out_keys=out + [("next", state_key, n) for n in names],
        )


class _MotionPath(nn.Module):
    """A motion encoder: conv stack over a flow-like map, optionally joined with the tiled action, then a ConvLSTM."""

    def __init__(self, image_channels: int, action_channels_input: int, action_channels_bottleneck: int,
                 widths: Sequence[int], encoder_kernels: Sequence[int], convlstm_channels: int,
                 convlstm_layers: int, kernel_size: int, convlstm_activation: str, activation: str, norm: str) -> None:
        super().__init__()
        self.encoder = ConvEncoder(image_channels + action_channels_input, widths, encoder_kernels, activation, norm)
        self.lstm = ConvLSTM(widths[-1] + action_channels_bottleneck, convlstm_channels, convlstm_layers,
                             kernel_size, convlstm_activation)


class Generator(FramePredictor):
    """Motion-content generator with an optional action input (ACVG's augmented flow map [o_t, a_t]).

    Args:
        image_size: square frame side; a multiple of 2**len(widths).
        action_dim: m, the normalized action size.
        widths: encoder widths per scale (official: 32, 64, 128 -> a 1/8-resolution bottleneck).
        encoder_kernels: encoder conv kernels per scale (official: 5, 5, 3).
        kernel_size: kernel of the ConvLSTM, combination, fusion and decoder convs (official: 3).
        convlstm_channels: ConvLSTM width (default widths[-1]; official 128).
        convlstm_layers: stacked ConvLSTM layers (official: 1).
        convlstm_activation: "relu" (official) or "tanh".
        action_join: "bottleneck" (tile a_t at the bottleneck and concatenate before the ConvLSTM, as the
            official code) or "input" (tile a_t at full resolution and concatenate to the input map).
        action_path: "motion" (ACVG: [o_t, a_t]), "content" (ACPNet: [x_t, a_t]) or "none" (VANet).
        motion_inputs: ("velocity",) = o_t; ("velocity", "acceleration") adds a second motion path over
            o_t - o_{t-1} (VANet).
        image_channels: 3 for RGB.
        output_mode: "tanh" (official: tanh of the last conv) or "residual" (x_t + F, clipped to [-1, 1],
            the paper's eq. x_{t+1} = x_t + F(x_t, o_t, a_t); starts as copy-last, learns faster).
        activation: hidden non-linearity of every conv block: "relu" (official), "leaky_relu" or "gelu".
        norm: "none" (official) or "group" (GroupNorm after every hidden conv).
        flow_scale: o_t (and o_t - o_{t-1}) is multiplied by this before the motion encoder (1 = official).
            Flow maps are small (|o_t| ~ 0.05 on average); scaling them gives the motion path an input on the
            scale of the content path's.
        action_head: the decoder's last layer is H_0 + sum_k a_k H_k (a_t the action paired with x_t): the
            predicted change (or displacement, in "warp" mode) is linear in the action by construction, as a
            camera's image motion is in its velocity. Off in the official architecture; ignored by generators
            without an action input (action_path="none").
        action_standardize: the generator reads (a_t - mean) / std of the training actions instead of a_t
            (buffers `action_mean`, `action_std`, set with `set_action_statistics`; identity until then).
            A normalized forward velocity sits around +0.6: uncentred, its product terms in the joins and the
            head are nearly collinear with the action-free ones and learn slowly. Off in the official code.
        warp_interpolation: how output_mode="warp" samples x_t: "bilinear" or "bicubic" (sharper over a
            long imagined rollout, where every frame is resampled again).
        warp_compose: with output_mode="warp", compose each imagined step's displacement onto the last
            real frame and sample that once (`acvg_rl.models.blocks.compose_warp`; four more state maps)
            instead of resampling the previous prediction: the same model but for the interpolation's
            repeated low-pass.
        conv_init: "xavier" (official: Glorot-uniform) or "kaiming" (He-uniform with the activation's gain)
            for the hidden convolutions of the encoders, combination, fusion and decoder.
        stochastic_channels: z > 0 makes the generator a latent-variable model (SVG-LP, Denton & Fergus 2018,
            with a spatial latent): each step draws z_t [z, H/8, W/8] and the combination reads it beside the
            content and motion features, so a sample commits to one future instead of averaging over them.
            z_t comes from a learned prior p(z_t | features_t) (a conv on those features), or, in training,
            from the posterior q(z_t | features_t, content encoding of the true x_{t+1}); the KL between them
            is returned by `step_with_target` (the objective's loss_kl). 0: deterministic (official).
    """

    def __init__(
        self,
        image_size: int = 64,
        action_dim: int = 2,
        widths: Sequence[int] = (32, 64, 128),
        encoder_kernels: Sequence[int] = (5, 5, 3),
        kernel_size: int = 3,
        convlstm_channels: int | None = None,
        convlstm_layers: int = 1,
        convlstm_activation: str = "relu",
        action_join: str = "bottleneck",
        action_path: str = "motion",
        motion_inputs: Sequence[str] = ("velocity",),
        image_channels: int = 3,
        output_mode: str = "tanh",
        activation: str = "relu",
        norm: str = "none",
        flow_scale: float = 1.0,
        action_head: bool = False,
        action_standardize: bool = False,
        warp_interpolation: str = "bilinear",
        warp_compose: bool = False,
        conv_init: str = "xavier",
        stochastic_channels: int = 0,
    ) -> None:
        super().__init__()
        widths = tuple(int(w) for w in widths)
        if action_join not in ACTION_JOINS:
            raise ValueError(f"action_join must be one of {ACTION_JOINS}, got {action_join!r}")
        if action_path not in ACTION_PATHS:
            raise ValueError(f"action_path must be one of {ACTION_PATHS}, got {action_path!r}")
        motion_inputs = tuple(motion_inputs)
        if motion_inputs not in (("velocity",), ("velocity", "acceleration")):
            raise ValueError(f"motion_inputs must be ('velocity',) or ('velocity', 'acceleration'), "
                             f"got {motion_inputs}")
        down = 2 ** len(widths)
        if image_size % down:
            raise ValueError(f"image_size {image_size} is not a multiple of 2**len(widths) = {down}")
        self.image_size, self.image_channels, self.action_dim = int(image_size), int(image_channels), int(action_dim)
        self.widths, self.action_join, self.action_path = widths, action_join, action_path
        self.motion_inputs = motion_inputs
        self.flow_scale = float(flow_scale)
        self.action_conditioned = action_path != "none"
        self.bottleneck_size = image_size // down
        convlstm_channels = widths[-1] if convlstm_channels is None else int(convlstm_channels)
        self.latent_shape = (widths[-1], self.bottleneck_size, self.bottleneck_size)

        def action_channels(path: str, where: str) -> int:
            return action_dim if action_path == path and action_join == where else 0

        self.motion = nn.ModuleDict({
            name: _MotionPath(image_channels, action_channels("motion", "input"),
                              action_channels("motion", "bottleneck"), widths, encoder_kernels, convlstm_channels,
                              convlstm_layers, kernel_size, convlstm_activation, activation, norm)
            for name in motion_inputs
        })
        self.content = ConvEncoder(image_channels + action_channels("content", "input"), widths, encoder_kernels,
                                   activation, norm)
        n_paths = len(motion_inputs)
        features = widths[-1] + action_channels("content", "bottleneck") + n_paths * convlstm_channels
        self.stochastic_channels = int(stochastic_channels)
        if self.stochastic_channels < 0:
            raise ValueError(f"stochastic_channels must be >= 0, got {stochastic_channels}")
        if self.stochastic_channels:  # (mu, log variance) of z_t; zero-initialised: both start at N(0, 1)
            z, pad = self.stochastic_channels, kernel_size // 2
            self.prior = nn.Conv2d(features, 2 * z, kernel_size, padding=pad)
            self.posterior = nn.Conv2d(features + widths[-1], 2 * z, kernel_size, padding=pad)
            for conv in (self.prior, self.posterior):
                nn.init.zeros_(conv.weight)
                nn.init.zeros_(conv.bias)
        self.combination = Combination(features + self.stochastic_channels, widths, kernel_size, activation, norm)
        self.fusion = SkipFusion([widths] * (1 + n_paths), widths, kernel_size, activation, norm)
        # A preset shared by every model may ask for the head: generators without an action input have none.
        action_head = bool(action_head) and self.action_conditioned
        self.decoder = Decoder(self.combination.out_channels, widths, image_channels, kernel_size, output_mode,
                               activation, norm, action_dim=action_dim if action_head else 0,
                               interpolation=warp_interpolation)
        if conv_init not in CONV_INITS:
            raise ValueError(f"conv_init must be one of {CONV_INITS}, got {conv_init!r}")
        if conv_init == "kaiming":
            kaiming_init_(self)
            if self.stochastic_channels:
                for conv in (self.prior, self.posterior):
                    nn.init.zeros_(conv.weight)
        # The content and motion encoders have one shape unless the action joins one input and not the other:
        # then a step runs them as one grouped convolution per stage (same values; fewer, larger kernels).
        self.grouped_encoders = encoders_groupable([self.content, *(m.encoder for m in self.motion.values())])
        if warp_compose and output_mode != "warp":
            raise ValueError(f"warp_compose needs output_mode='warp', got {output_mode!r}")
        self.warp_compose = bool(warp_compose)
        self.action_standardize = bool(action_standardize) and self.action_conditioned
        if self.action_standardize:
            self.register_buffer("action_mean", torch.zeros(action_dim))
            self.register_buffer("action_std", torch.ones(action_dim))

    def set_action_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """The training actions' per-dimension mean and standard deviation (used if action_standardize)."""
        _set_action_statistics(self, self.action_dim, mean, std)

    def _standardized(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_mean) / self.action_std if self.action_standardize else action

    @property
    def state_names(self) -> tuple[str, ...]:
        names = tuple(f"{path}_{n}" for path, m in self.motion.items() for n in m.lstm.state_names)
        names += ("prev_flow",) if "acceleration" in self.motion else ()
        return names + (COMPOSED_WARP_STATE if self.warp_compose else ())

    def _split_state(self, state: tuple[torch.Tensor, ...]) -> tuple[tuple[torch.Tensor, ...], tuple[torch.Tensor, ...]]:
        """(the motion paths' recurrent state, the composed warp's state: empty without warp_compose)."""
        n = len(COMPOSED_WARP_STATE) if self.warp_compose else 0
        return tuple(state[:len(state) - n]), tuple(state[len(state) - n:])

    def init_state(self, batch: int, device=None, dtype=None) -> tuple[torch.Tensor, ...]:
        s = self.bottleneck_size
        state = tuple(t for m in self.motion.values() for t in m.lstm.init_state(batch, s, s, device, dtype))
        if "acceleration" in self.motion:  # o_{-1} = 0, so the first acceleration is o_0 - 0
            hw = self.image_size
            state += (torch.zeros(batch, self.image_channels, hw, hw, device=device, dtype=dtype),)
        if self.warp_compose:  # anchor, displacement, correction, previous output
            hw, c = self.image_size, self.image_channels
            state += tuple(torch.zeros(batch, n, hw, hw, device=device, dtype=dtype) for n in (c, 2, c, c))
        return state

    def _join(self, features: torch.Tensor, action: torch.Tensor, path: str, where: str) -> torch.Tensor:
        if self.action_path == path and self.action_join == where:
            tiled = tile_action(action, *features.shape[-2:])
            if channels_innermost(features):
                # an expanded tile has no layout: the concatenation would come out NCHW and the next
                # convolution convert it back; a 2-channel NHWC copy keeps it channels_last
                tiled = tiled.contiguous(memory_format=torch.channels_last)
            return torch.cat([features, tiled], dim=1)
        return features

    def _motion_inputs(self, flow: torch.Tensor, action: torch.Tensor, state: tuple[torch.Tensor, ...]) -> list:
        """Each motion encoder's input map: o_t (and o_t - o_{t-1}) scaled, joined with a_t where configured."""
        inputs = {"velocity": flow * self.flow_scale}
        if "acceleration" in self.motion:
            inputs["acceleration"] = (flow - state[-1]) * self.flow_scale
        return [self._join(inputs[name], action, "motion", "input") for name in self.motion]

    def _recur(self, encoded: list[torch.Tensor], flow: torch.Tensor, action: torch.Tensor,
               state: tuple[torch.Tensor, ...]) -> tuple[list[torch.Tensor], tuple[torch.Tensor, ...]]:
        """Every motion path's ConvLSTM over its encoded map; returns (ConvLSTM outputs, new state)."""
        outs, new_state, i = [], [], 0
        for x, path in zip(encoded, self.motion.values()):
            n = len(path.lstm.state_names)
            h, *s = path.lstm(self._join(x, action, "motion", "bottleneck"), *state[i:i + n])
            outs.append(h)
            new_state += s
            i += n
        if "acceleration" in self.motion:
            new_state.append(flow)
        return outs, tuple(new_state)

    def observe(self, frame, flow, action, state):
        # Only the motion path is recurrent: skipping content and decoder leaves the state unchanged.
        action = self._standardized(action)
        state, warp_state = self._split_state(state)
        encoded = [path.encoder(x)[0] for path, x in zip(self.motion.values(), self._motion_inputs(flow, action, state))]
        return self._recur(encoded, flow, action, state)[1] + warp_state

    #: without a graph, encode one row for a batch whose rows have the same inputs (`_one_input`); False: every row
    encode_shared_rows: bool = True

    @property
    def stochastic(self) -> bool:
        return self.stochastic_channels > 0

    def _latent_variable(self, features: torch.Tensor, action: torch.Tensor, target: torch.Tensor | None
                         ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """z_t ~ the prior (target None) or the posterior given the true x_{t+1}; -> (z_t, KL(q || p) [B] or None)."""
        prior_mu, prior_logvar = self.prior(features).float().chunk(2, dim=1)
        prior_logvar = prior_logvar.clamp(-10.0, 10.0)
        if target is None:
            mu, logvar, kl = prior_mu, prior_logvar, None
        else:
            encoded = self.content(self._join(target, action, "content", "input"))[0]
            mu, logvar = self.posterior(torch.cat([features, encoded], dim=1)).float().chunk(2, dim=1)
            logvar = logvar.clamp(-10.0, 10.0)
            kl = 0.5 * (prior_logvar - logvar + (logvar.exp() + (mu - prior_mu) ** 2) / prior_logvar.exp() - 1.0)
            kl = kl.sum(dim=(1, 2, 3))
        z = mu + (0.5 * logvar).exp() * torch.randn_like(mu)
        return z.to(features.dtype), kl

    def step(self, frame, flow, action, state):
        return self._step(frame, flow, action, state, None)[:3]

    def step_with_target(self, frame, flow, action, state, target):
        """A training step whose z_t is drawn from the posterior given the true next frame `target`
        [B, 3, H, W]: -> (x~_{t+1}, chi~_{t+1}, state, KL(q || p) [B]). Only for stochastic generators."""
        if not self.stochastic:
            raise ValueError("step_with_target is for stochastic generators (stochastic_channels > 0)")
        return self._step(frame, flow, action, state, target)

    def _encode(self, frame, flow, action, state):
        """The encoders and the skip fusion: -> (the bottlenecks, the fused skips)."""
        inputs = [self._join(frame, action, "content", "input"), *self._motion_inputs(flow, action, state)]
        encoders = [self.content, *(path.encoder for path in self.motion.values())]
        if self.grouped_encoders:
            bottlenecks, skips = run_grouped_encoders(encoders, inputs)
            return bottlenecks, self.fusion.fuse_concatenated(skips)
        bottlenecks, skips = zip(*(encoder(x) for encoder, x in zip(encoders, inputs)))
        return bottlenecks, self.fusion(skips)

    @torch.compiler.disable  # a data-dependent branch: torch.compile breaks the graph here, by design and silently
    def _one_input(self, frame, flow, state) -> bool:
        """Whether every batch row has the same encoder inputs (a planner's candidates at their first imagined
        step) and the encoders do not read the action: then one row is encoded for all."""
        if (not self.encode_shared_rows or frame.shape[0] < 2 or torch.is_grad_enabled()
                or self.action_join == "input" and self.action_conditioned):
            return False
        tensors = (frame, flow, state[-1]) if "acceleration" in self.motion else (frame, flow)
        return all(bool((x == x[:1]).all()) for x in tensors)

    def _step(self, frame, flow, action, state, target):
        action = self._standardized(action)
        state, warp_state = self._split_state(state)
        if self._one_input(frame, flow, state):
            b = frame.shape[0]
            bottlenecks, fused = self._encode(frame[:1], flow[:1], action[:1], tuple(s[:1] for s in state))
            bottlenecks = [x.expand(b, *x.shape[1:]) for x in bottlenecks]
            fused = [x.expand(b, *x.shape[1:]) for x in fused]
        else:
            bottlenecks, fused = self._encode(frame, flow, action, state)
        motion_out, new_state = self._recur(list(bottlenecks[1:]), flow, action, state)
        content = self._join(bottlenecks[0], action, "content", "bottleneck")
        features, kl = torch.cat([content, *motion_out], dim=1), None
        if self.stochastic:
            z, kl = self._latent_variable(features, action, target)
            features = torch.cat([features, z], dim=1)
        latent = self.combination(features)
        if not self.warp_compose:
            return self.decoder(latent, fused, frame, action), latent, new_state, kl
        out = self.decoder.head_output(latent, fused, frame, action)
        prediction, warp_state = compose_warp(out, frame, warp_state, self.decoder.interpolation)
        return prediction, latent, new_state + warp_state, kl
