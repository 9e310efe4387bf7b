"""Convolutional LSTM (Shi et al. 2015): a cell and a stack whose state is plain tensors (h, c per layer).

The state is a flat tuple (h_0, c_0, h_1, c_1, ...) so a rollout can be stepped, stored in a tensordict
under `state_names`, and resumed.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from acvg_rl.models.blocks import channels_innermost

_ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh}


class ConvLSTMCell(nn.Module):
    """One ConvLSTM layer: gates from a single "same" conv over [x, h].

    activation: the cell-input and output non-linearity. The official ACVG code uses Keras'
    ConvLSTMCell with activation="relu" (the default here); "tanh" is the textbook choice.
    Gates use the logistic sigmoid (Keras' default there is hard_sigmoid).
    """

    def __init__(self, in_channels: int, hidden_channels: int, kernel_size: int = 3, activation: str = "relu") -> None:
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        if kernel_size % 2 != 1:
            raise ValueError(f"kernel_size must be odd, got {kernel_size}")
        self.in_channels = in_channels
        self.hidden_channels = hidden_channels
        self.activation = activation
        self._act = _ACTIVATIONS[activation]
        self.conv = nn.Conv2d(in_channels + hidden_channels, 4 * hidden_channels, kernel_size, padding=kernel_size // 2)
        nn.init.xavier_uniform_(self.conv.weight)
        nn.init.zeros_(self.conv.bias)
        with torch.no_grad():  # forget-gate bias 1 (Keras unit_forget_bias): remember by default early in training
            self.conv.bias[hidden_channels:2 * hidden_channels].fill_(1.0)

    def forward(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        xh = torch.cat([x, h], dim=1)
        if channels_innermost(x):
            # [x, h] comes out NCHW when h's layout is ambiguous (the zero initial state, a batch of one):
            # copy it to NHWC here (4k values) rather than let the convolution take its NCHW path
            xh = xh.contiguous(memory_format=torch.channels_last)
        i, f, g, o = self.conv(xh).chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * self._act(g)
        h = torch.sigmoid(o) * self._act(c)
        return h, c


class ConvLSTM(nn.Module):
    """A stack of ConvLSTM cells; layer l reads layer l-1's h.

    forward(x [B, C, h, w], h_0, c_0, ..., h_{L-1}, c_{L-1}) -> (out = h_{L-1}, h_0', c_0', ...).
    """

    def __init__(
        self,
        in_channels: int,
        hidden_channels: int | Sequence[int] = 128,
        num_layers: int = 1,
        kernel_size: int = 3,
        activation: str = "relu",
    ) -> None:
        super().__init__()
        if isinstance(hidden_channels, int):
            hidden_channels = [hidden_channels] * num_layers
        hidden_channels = [int(c) for c in hidden_channels]
        if len(hidden_channels) != num_layers or num_layers < 1:
            raise ValueError(f"need num_layers >= 1 hidden widths, got {hidden_channels} for {num_layers} layers")
        self.hidden_channels = tuple(hidden_channels)
        cells, c = [], in_channels
        for hc in hidden_channels:
            cells.append(ConvLSTMCell(c, hc, kernel_size, activation))
            c = hc
        self.cells = nn.ModuleList(cells)

    @property
    def out_channels(self) -> int:
        return self.hidden_channels[-1]

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(f"{kind}{i}" for i in range(len(self.cells)) for kind in ("h", "c"))

    def init_state(self, batch: int, height: int, width: int, device=None, dtype=None) -> tuple[torch.Tensor, ...]:
        """Zero state (the official code starts every sequence from zeros)."""
        return tuple(
            torch.zeros(batch, hc, height, width, device=device, dtype=dtype)
            for hc in self.hidden_channels for _ in ("h", "c")
        )

    def forward(self, x: torch.Tensor, *state: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if len(state) != 2 * len(self.cells):
            raise ValueError(f"expected {2 * len(self.cells)} state tensors (h, c per layer), got {len(state)}")
        new_state = []
        for i, cell in enumerate(self.cells):
            h, c = cell(x, state[2 * i], state[2 * i + 1])
            new_state += [h, c]
            x = h
        return (x, *new_state)

    def td_module(self, in_key="features", out_key="convlstm_out", state_key="convlstm") -> TensorDictModule:
        """TensorDictModule: [in_key, (state_key, h0), (state_key, c0), ...] ->
        [out_key, ("next", state_key, h0), ...] (TorchRL's recurrent-state convention)."""
        names = self.state_names
        return TensorDictModule(
            self,
            in_keys=[in_key, *[(state_key, n) for n in names]],
            out_keys=[out_key, *[("next", state_key, n) for n in names]],
        )
