"""The ACVG actor: a~_{t+1} = F_A(a_t, chi~_{t+1}) (paper eq. 14-16; official src/acpnet.py `Action_predictor`).

  recurrent part   alpha_t = LSTMCell(a_t | a_{0:t-1})
  decoder part     feature = flatten(maxpool(relu(conv3x3(chi~_{t+1}))))
                   a~_{t+1} = MLP([alpha_t, feature])

The MLP follows the official `action_decoder`: Linear widths (128, 64, 128, 32) -> m, each hidden Linear
followed by a normalization, dropout 0.2 after the third and fourth, and no other non-linearity.
The official code uses BatchNorm; the default here is LayerNorm so a single imagined trajectory
(batch 1, or one env step) behaves the same as a batch.

Output: unbounded (linear), as the official code. RoAM's normalized actions (v / 0.1 m/s, turn rate /
1.8 rad/s) reach about 2.2 and 1.6, so a tanh squashed to [-1, 1] would clip real actions; set
`action_bound` to get `action_bound * tanh(.)` instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from acvg_rl.models.blocks import set_action_statistics as _set_action_statistics

_NORMS = ("layer", "batch", "none")


def _norm(kind: str, width: int) -> nn.Module:
    return {"layer": lambda: nn.LayerNorm(width), "batch": lambda: nn.BatchNorm1d(width), "none": nn.Identity}[kind]()


class Actor(nn.Module):
    """Action predictor over past actions and the generator's latent.

    Args:
        action_dim: m.
        latent_shape: (C, h, w) of chi~ (the generator's `latent_shape`); h and w even.
        hidden: LSTMCell width (official: m, i.e. 2).
        conv_channels: channels of the conv over chi~ (official a_filters = 32).
        mlp_widths: hidden widths of the decoder MLP (official: 128, 64, 128, 32).
        dropout: dropout after the 3rd and 4th hidden layers (official: 0.2).
        norm: "layer" (default), "batch" (official) or "none".
        action_bound: None (linear output, official) or b > 0 for b * tanh.
        residual: predict the change, a~_{t+1} = a_t + head(...), its last layer zero at the start (so an
            untrained actor holds the last action: the reference a smooth controller makes hard to beat).
        standardize: the LSTM reads (a_t - mean) / std of the training actions and the residual change is
            in those units, std * head(...) (buffers `action_mean`, `action_std`, set with
            `set_action_statistics`; identity until then). Without it, an action dimension that varies
            little around a large mean (a forward velocity) barely moves the 2-unit LSTM.
        autoregression: k > 0 (with `residual`): the change is added to a fixed linear prediction from the
            last k actions, a~_{t+1} = W [a_{t-k+1}, .., a_t] + b + head(...), instead of to a_t. W and b
            are buffers fitted in closed form on the training actions (`set_autoregression`, from
            `acvg_rl.data.dataset.action_autoregression`); until then W holds a_t (the plain residual actor).
            The last k actions travel in the state as "history". Not in the official code: a controller's
            actions are partly predictable from its own past (docs/experiments.md), and a linear predictor
            gets that part without training, where the closed-loop gradient found it only in some runs.
    """

    def __init__(
        self,
        action_dim: int = 2,
        latent_shape: Sequence[int] = (128, 8, 8),
        hidden: int | None = None,
        conv_channels: int = 32,
        mlp_widths: Sequence[int] = (128, 64, 128, 32),
        dropout: float = 0.2,
        norm: str = "layer",
        action_bound: float | None = None,
        residual: bool = False,
        standardize: bool = False,
        autoregression: int = 0,
    ) -> None:
        super().__init__()
        if autoregression < 0 or (autoregression and not residual):
            raise ValueError(f"autoregression must be 0, or k > 0 with residual=True; got {autoregression} "
                             f"(residual={residual})")
        if norm not in _NORMS:
            raise ValueError(f"norm must be one of {_NORMS}, got {norm!r}")
        c, h, w = (int(v) for v in latent_shape)
        if h % 2 or w % 2:
            raise ValueError(f"latent spatial size must be even for the 2x max-pool, got {h}x{w}")
        self.action_dim = int(action_dim)
        self.hidden = int(hidden) if hidden is not None else self.action_dim
        self.action_bound = None if action_bound is None else float(action_bound)
        self.lstm = nn.LSTMCell(self.action_dim, self.hidden)
        self.conv = nn.Sequential(nn.Conv2d(c, conv_channels, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2), nn.Flatten())
        layers, width = [], self.hidden + conv_channels * (h // 2) * (w // 2)
        for i, out in enumerate(mlp_widths):
            layers += [nn.Linear(width, out)]
            if i >= 2 and dropout > 0:
                layers += [nn.Dropout(dropout)]
            layers += [_norm(norm, out)]
            width = out
        layers += [nn.Linear(width, self.action_dim)]
        self.mlp = nn.Sequential(*layers)
        self.residual = bool(residual)
        self.standardize = bool(standardize)
        if self.standardize:
            self.register_buffer("action_mean", torch.zeros(self.action_dim))
            self.register_buffer("action_std", torch.ones(self.action_dim))
        self.autoregression = int(autoregression)
        if self.autoregression:
            m, k = self.action_dim, self.autoregression
            hold = torch.zeros(m, k * m)
            hold[:, (k - 1) * m:] = torch.eye(m)  # W [.., a_t] = a_t until set_autoregression
            self.register_buffer("ar_weight", hold)
            self.register_buffer("ar_bias", torch.zeros(m))
        self._init()
        if self.residual:
            nn.init.zeros_(self.mlp[-1].weight)

    def _init(self) -> None:
        # Official: Glorot-uniform convs / LSTM inputs, N(0, 0.02) dense layers, zero biases, forget bias 1.
        nn.init.xavier_uniform_(self.conv[0].weight)
        nn.init.zeros_(self.conv[0].bias)
        for m in self.mlp:
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, 0.0, 0.02)
                nn.init.zeros_(m.bias)
        nn.init.xavier_uniform_(self.lstm.weight_ih)
        nn.init.orthogonal_(self.lstm.weight_hh)
        nn.init.zeros_(self.lstm.bias_ih)
        nn.init.zeros_(self.lstm.bias_hh)
        with torch.no_grad():
            self.lstm.bias_ih[self.hidden:2 * self.hidden].fill_(1.0)

    def set_action_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """The training actions' per-dimension mean and standard deviation (used if standardize)."""
        _set_action_statistics(self, self.action_dim, mean, std)

    def set_autoregression(self, weight: torch.Tensor, bias: torch.Tensor) -> None:
        """The fixed linear predictor a_{t+1} ~ weight [a_{t-k+1}, .., a_t] + bias (weight [m, k*m], oldest
        action first; bias [m]) that the change is added to (`autoregression` = k)."""
        m, k = self.action_dim, self.autoregression
        weight, bias = torch.as_tensor(weight, dtype=torch.float32), torch.as_tensor(bias, dtype=torch.float32)
        if not k or weight.shape != (m, k * m) or bias.shape != (m,) or not (weight.isfinite().all() and bias.isfinite().all()):
            raise ValueError(f"an actor with autoregression={k} takes a finite weight [{m}, {k * m}] and bias [{m}], "
                             f"got {tuple(weight.shape)} and {tuple(bias.shape)}")
        self.ar_weight.copy_(weight)
        self.ar_bias.copy_(bias)

    @property
    def state_names(self) -> tuple[str, ...]:
        return ("h", "c") + (("history",) if self.autoregression else ())

    def init_state(self, batch: int, device=None, dtype=None) -> tuple[torch.Tensor, ...]:
        z = torch.zeros(batch, self.hidden, device=device, dtype=dtype)
        if not self.autoregression:
            return z, z.clone()
        return z, z.clone(), torch.zeros(batch, self.autoregression * self.action_dim, device=device, dtype=dtype)

    def _remember(self, action: torch.Tensor, state: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
        """The last k actions, a_t appended (empty without autoregression)."""
        if not self.autoregression:
            return ()
        return (torch.cat([state[2][:, self.action_dim:], action.to(state[2].dtype)], dim=-1),)

    def observe(self, action: torch.Tensor, state: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
        """LSTMCell update over a past action whose successor is not predicted (the context warm-up)."""
        return tuple(self.lstm(self._standardized(action), state[:2])) + self._remember(action, state)

    def _standardized(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_mean) / self.action_std if self.standardize else action

    def step(self, action: torch.Tensor, latent: torch.Tensor, state: tuple[torch.Tensor, ...]):
        """a_t [B, m], chi~_{t+1} [B, C, h, w], state (h, c[, history]) -> (a~_{t+1} [B, m], new state)."""
        h, c = self.lstm(self._standardized(action), state[:2])
        history = self._remember(action, state)
        out = self.mlp(torch.cat([h, self.conv(latent)], dim=-1))
        if self.standardize:
            out = out * self.action_std if self.residual else out * self.action_std + self.action_mean
        if self.residual:
            # elementwise, not a matmul: autocast would run a matmul in bf16, and the prior is the whole
            # prediction until the head learns
            base = (history[0][:, None, :] * self.ar_weight).sum(-1) + self.ar_bias if history else action
            out = base + out
            if self.action_bound is not None:
                out = out.clamp(-self.action_bound, self.action_bound)
        elif self.action_bound is not None:
            out = self.action_bound * torch.tanh(out)
        return out, (h, c) + history

    def forward(self, action: torch.Tensor, latent: torch.Tensor, *state: torch.Tensor):
        """Flat, tensordict-friendly step; any leading batch dims. -> (a~_{t+1}, h, c[, history])."""
        lead = action.shape[:-1]
        out, state = self.step(action.reshape(-1, action.shape[-1]), latent.reshape(-1, *latent.shape[-3:]),
                               tuple(s.reshape(-1, s.shape[-1]) for s in state))
        return (out.reshape(*lead, -1),) + tuple(s.reshape(*lead, -1) for s in state)

    def td_module(self, state_key: str = "actor") -> TensorDictModule:
        """TensorDictModule: ["action", ("next", "latent"), (state_key, name) for name in state_names] ->
        [("next", "action_pred"), ("next", state_key, name)...]."""
        return TensorDictModule(
            self,
            in_keys=["action", ("next", "latent"), *[(state_key, n) for n in self.state_names]],
            out_keys=[("next", "action_pred"), *[("next", state_key, n) for n in self.state_names]],
        )
