"""MCNet (Villegas et al., ICLR 2017) as its public code builds it (rubenvillegas/iclr2017mcnet, src/mcnet.py).

One step t: (x_t, o_t, state) -> (x~_{t+1}, h_comb, new state); actions are ignored (MCNet has none).

  motion encoder   d_t = gray(x_t) - gray(x_{t-1}) in [0, 1] units -> conv 5x5 gf, pool, 5x5 2gf, pool,
                   7x7 4gf, pool (ReLU; the pre-pool maps are the motion skips)          (motion_enc)
  ConvLSTM         3x3, 4gf channels, tanh                                              (BasicConvLSTMCell)
  content encoder  x_t -> 2x 3x3 gf, pool, 2x 3x3 2gf, pool, 3x 3x3 4gf, pool (ReLU, VGG-like;
                   the last map before each pool is the content skip)                   (content_enc)
  combination      [h_dyn, h_cont] -> 3x3 4gf, 2gf, 4gf (ReLU) = h_comb, the latent      (comb_layers)
  residuals        per scale: [motion skip, content skip] -> 3x3 conv + ReLU, 3x3 conv   (residual)
  decoder          per scale, coarse to fine: zero-filled 2x unpooling, ReLU(unpooled + residual), then the
                   mirror of the content stage (3x3 convs 4gf 4gf 2gf | 2gf gf | gf c), ReLU, tanh at the end
                                                                                        (dec_cnn)

Choices where the public code leaves room, or where this project's interface differs:
- The motion input is the grey-level difference even for RGB data: the code converts every frame to grey
  (tf.image.rgb_to_grayscale, ITU-R BT.601 weights) before differencing, for c_dim=3 as well (its forward and
  the Sports-1M loader, src/utils.py load_s1m_data), so the motion encoder has one input channel. Grey is linear, so
  gray(x_t) - gray(x_{t-1}) = gray(o_t); the code's frames are differenced in [0, 1] (inverse_transform),
  ours are in [-1, 1], hence the factor 1/2.
- The code's decoder "deconvolutions" are stride-1 'SAME' transposed convs: a stride-1 transposed conv is a
  conv with a flipped kernel (same function class, same parameter count), so plain convs are used here.
- The code warms the ConvLSTM up on K-1 differences of K frames; here every context step t = 0..K-1 is a step
  (o_0 = 0, the project's pairing), so the cell sees one extra zero difference first.
- BasicConvLSTMCell adds a constant forget bias of 1 to a zero-initialised bias; here the learnable forget bias
  starts at 1 (the same function at initialisation).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from acvg_rl.models.blocks import Combination, ConvEncoder, conv_act, init_conv_
from acvg_rl.models.conv_lstm import ConvLSTM
from acvg_rl.models.generator import FramePredictor

#: tf.image.rgb_to_grayscale's weights (ITU-R BT.601 luma), what MCNet's code applies before differencing.
GRAY_WEIGHTS = (0.2989, 0.5870, 0.1140)
#: Convs per content-encoder stage (VGG-like: cont_conv1_1..2, cont_conv2_1..2, cont_conv3_1..3).
CONTENT_CONVS = (2, 2, 3)
#: Motion-encoder kernels (dyn_conv1..3).
MOTION_KERNELS = (5, 5, 7)


def unpool_zero_filled(x: torch.Tensor) -> torch.Tensor:
    """MCNet's FixedUnPooling (ops.UnPooling2x2ZeroFilled): [B, C, H, W] -> [B, C, 2H, 2W] with x[h, w] at
    (2h, 2w) and zeros at the other three positions of each 2x2 block."""
    b, c, h, w = x.shape
    out = x.new_zeros(b, c, 2 * h, 2 * w)
    out[:, :, ::2, ::2] = x
    return out


class VGGEncoder(ConvEncoder):
    """MCNet's content encoder: stages of 3x3 conv + ReLU (CONTENT_CONVS per stage), each ending in a skip and
    a 2x max-pool. Only the stages differ from `ConvEncoder`, whose forward it uses."""

    def __init__(self, in_channels: int, widths: Sequence[int], convs_per_stage: Sequence[int] = CONTENT_CONVS) -> None:
        nn.Module.__init__(self)  # ConvEncoder's stages are one conv each: built here instead
        self.widths = tuple(int(w) for w in widths)
        stages, c = [], in_channels
        for w, n in zip(widths, convs_per_stage):
            layers = []
            for _ in range(n):
                layers.append(conv_act(c, w, 3, "relu"))
                c = w
            stages.append(nn.Sequential(*layers))
        self.stages = nn.ModuleList(stages)
        init_conv_(self)


class ResidualSkips(nn.Module):
    """MCNet's `residual`: at scale l, [motion skip, content skip] -> 3x3 conv + ReLU -> 3x3 conv (linear),
    both of the content skip's width."""

    def __init__(self, motion_widths: Sequence[int], content_widths: Sequence[int]) -> None:
        super().__init__()
        self.fusers = nn.ModuleList(
            nn.Sequential(conv_act(m + c, c, 3, "relu"), nn.Conv2d(c, c, 3, padding=1))
            for m, c in zip(motion_widths, content_widths))
        init_conv_(self)

    def forward(self, skips: Sequence[Sequence[torch.Tensor]]) -> list[torch.Tensor]:
        motion, content = skips
        return [fuse(torch.cat([m, c], dim=1)) for fuse, m, c in zip(self.fusers, motion, content)]


class UnpoolDecoder(nn.Module):
    """MCNet's `dec_cnn`: per scale, coarse to fine, unpool (zero-filled), ReLU(unpooled + residual), then the
    mirror of that content stage: 3x3 convs keeping the width, the last one narrowing to the next finer scale's
    width (or to the image channels, through tanh, at full resolution)."""

    def __init__(self, widths: Sequence[int], out_channels: int = 3,
                 convs_per_stage: Sequence[int] = CONTENT_CONVS) -> None:
        super().__init__()
        stages = []
        for i in reversed(range(len(widths))):
            w, n = widths[i], convs_per_stage[i]
            out = widths[i - 1] if i > 0 else out_channels
            convs = [nn.Conv2d(w, w, 3, padding=1) for _ in range(n - 1)] + [nn.Conv2d(w, out, 3, padding=1)]
            stages.append(nn.ModuleList(convs))
        self.stages = nn.ModuleList(stages)
        init_conv_(self)

    def forward(self, h_comb: torch.Tensor, residuals: Sequence[torch.Tensor]) -> torch.Tensor:
        x = h_comb
        last = len(self.stages) - 1
        for s, (stage, res) in enumerate(zip(self.stages, reversed(residuals))):
            x = torch.relu(unpool_zero_filled(x) + res)
            for j, conv in enumerate(stage):
                x = conv(x)
                x = torch.tanh(x) if (s == last and j == len(stage) - 1) else torch.relu(x)
        return x


class _MotionPath(nn.Module):
    """The motion encoder and its ConvLSTM (the attributes the network-health measures look for)."""

    def __init__(self, gf: int, convlstm_channels: int) -> None:
        super().__init__()
        widths = (gf, 2 * gf, 4 * gf)
        self.encoder = ConvEncoder(1, widths, MOTION_KERNELS, "relu")
        self.lstm = ConvLSTM(widths[-1], convlstm_channels, 1, 3, "tanh")


class MCNet(FramePredictor):
    """MCNet's generator (Villegas et al. 2017, its public code's architecture) behind the `FramePredictor`
    interface: no action input, one ConvLSTM state (h0, c0 of the motion path).

    Args:
        image_size: square frame side; a multiple of 8 (three 2x poolings).
        action_dim: m; accepted for the interface, never read.
        gf: the base width (the code's gf_dim = 64): scales gf, 2gf, 4gf.
        convlstm_channels: the ConvLSTM width (None: 4gf, the code's 256 at gf = 64).
        image_channels: 3 for RGB (the content encoder's input and the output).
    """

    action_conditioned = False

    def __init__(self, image_size: int = 64, action_dim: int = 2, gf: int = 64, convlstm_channels: int | None = None,
                 image_channels: int = 3) -> None:
        super().__init__()
        if image_size % 8:
            raise ValueError(f"image_size {image_size} is not a multiple of 2**3 = 8 (MCNet pools three times)")
        gf = int(gf)
        if gf < 1:
            raise ValueError(f"MCNet's base width gf must be >= 1, got {gf}")
        self.image_size, self.image_channels, self.action_dim = int(image_size), int(image_channels), int(action_dim)
        self.gf = gf
        self.widths = (gf, 2 * gf, 4 * gf)
        convlstm_channels = 4 * gf if convlstm_channels is None else int(convlstm_channels)
        self.bottleneck_size = self.image_size // 8
        self.latent_shape = (4 * gf, self.bottleneck_size, self.bottleneck_size)
        self.register_buffer("gray_weights", torch.tensor(GRAY_WEIGHTS).view(1, 3, 1, 1), persistent=False)
        self.motion = nn.ModuleDict({"difference": _MotionPath(gf, convlstm_channels)})
        self.content = VGGEncoder(self.image_channels, self.widths)
        self.combination = Combination(convlstm_channels + 4 * gf, self.widths, 3, "relu")
        self.fusion = ResidualSkips(self.widths, self.widths)
        self.decoder = UnpoolDecoder(self.widths, self.image_channels)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(f"difference_{n}" for n in self.motion["difference"].lstm.state_names)

    def init_state(self, batch: int, device=None, dtype=None) -> tuple[torch.Tensor, ...]:
        s = self.bottleneck_size
        return self.motion["difference"].lstm.init_state(batch, s, s, device, dtype)

    def motion_input(self, flow: torch.Tensor) -> torch.Tensor:
        """o_t [B, C, H, W] in [-1, 1] units -> MCNet's grey-level difference [B, 1, H, W] in [0, 1] units."""
        if flow.shape[1] == 3:
            return 0.5 * (flow * self.gray_weights.to(flow.dtype)).sum(1, keepdim=True)
        return 0.5 * flow.mean(1, keepdim=True)  # one channel already grey; otherwise the channel mean

    def _motion(self, flow: torch.Tensor, state: tuple[torch.Tensor, ...]):
        path = self.motion["difference"]
        x, skips = path.encoder(self.motion_input(flow))
        h, *new_state = path.lstm(x, *state)
        return h, skips, tuple(new_state)

    def observe(self, frame, flow, action, state):
        return self._motion(flow, state)[2]

    def step(self, frame, flow, action, state):
        h_dyn, motion_skips, new_state = self._motion(flow, state)
        h_cont, content_skips = self.content(frame)
        h_comb = self.combination(torch.cat([h_dyn, h_cont], dim=1))
        residuals = self.fusion([motion_skips, content_skips])
        return self.decoder(h_comb, residuals), h_comb, new_state
