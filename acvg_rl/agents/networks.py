"""A goal-conditioned image policy and value: small convolutional networks over what both the real env
(through `acvg_rl.world_model.make_model_env`) and imagination observe: "frame", "flow" and "goal"."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator

#: what the policy and value read: observed in imagination and, through make_model_env, on the real env
OBSERVATION_KEYS = ("frame", "flow", "goal")


def _encoder(in_channels: int, image_size: int, widths: Sequence[int], hidden: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    c, s = in_channels, image_size
    for w in widths:
        layers += [nn.Conv2d(c, w, 4, stride=2, padding=1), nn.ELU()]
        c, s = w, s // 2
    return nn.Sequential(*layers, nn.Flatten(), nn.Linear(c * s * s, hidden), nn.ELU())


class ImagePolicy(nn.Module):
    """(frame, flow, goal) [*, 3, S, S] each -> action [*, m] inside [low, high] (a tanh squashed to the box)."""

    def __init__(self, image_size: int, low: torch.Tensor, high: torch.Tensor, widths: Sequence[int] = (16, 32, 32),
                 hidden: int = 64, keys: Sequence[str] = OBSERVATION_KEYS) -> None:
        super().__init__()
        self.keys = tuple(keys)
        self.encoder = _encoder(3 * len(self.keys), image_size, widths, hidden)
        self.head = nn.Linear(hidden, low.numel())
        self.register_buffer("action_centre", ((high + low) / 2).float())
        self.register_buffer("action_half_range", ((high - low) / 2).float())

    def forward(self, *observations: torch.Tensor) -> torch.Tensor:
        x = torch.cat(observations, dim=-3)
        lead = x.shape[:-3]
        z = self.encoder(x.reshape(-1, *x.shape[-3:]))
        return (self.action_centre + self.action_half_range * torch.tanh(self.head(z))).reshape(*lead, -1)


class ImageNormalParams(nn.Module):
    """(frame, flow, goal) [*, 3, S, S] each -> (loc, scale) [*, m] each: a Normal over the action before a tanh
    squashes it into the box (scale > 0: NormalParamExtractor's biased softplus)."""

    def __init__(self, image_size: int, action_dim: int, widths: Sequence[int] = (16, 32, 32), hidden: int = 64,
                 keys: Sequence[str] = OBSERVATION_KEYS) -> None:
        super().__init__()
        self.keys = tuple(keys)
        self.encoder = _encoder(3 * len(self.keys), image_size, widths, hidden)
        self.head = nn.Linear(hidden, 2 * action_dim)
        self.normal_params = NormalParamExtractor()

    def forward(self, *observations: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat(observations, dim=-3)
        lead = x.shape[:-3]
        loc, scale = self.normal_params(self.head(self.encoder(x.reshape(-1, *x.shape[-3:]))))
        return loc.reshape(*lead, -1), scale.reshape(*lead, -1)


class ImageValue(nn.Module):
    """(frame, flow, goal) -> V [*, 1]."""

    def __init__(self, image_size: int, widths: Sequence[int] = (16, 32, 32), hidden: int = 64,
                 keys: Sequence[str] = OBSERVATION_KEYS) -> None:
        super().__init__()
        self.keys = tuple(keys)
        self.encoder = _encoder(3 * len(self.keys), image_size, widths, hidden)
        self.head = nn.Linear(hidden, 1)

    def forward(self, *observations: torch.Tensor) -> torch.Tensor:
        x = torch.cat(observations, dim=-3)
        lead = x.shape[:-3]
        return self.head(self.encoder(x.reshape(-1, *x.shape[-3:]))).reshape(*lead, 1)


class ImageQValue(nn.Module):
    """(frame, flow, goal, action) -> Q [*, 1]: the observations' encoding joined with the action in an MLP."""

    def __init__(self, image_size: int, action_dim: int, widths: Sequence[int] = (16, 32, 32), hidden: int = 64,
                 keys: Sequence[str] = OBSERVATION_KEYS) -> None:
        super().__init__()
        self.keys = tuple(keys)
        self.encoder = _encoder(3 * len(self.keys), image_size, widths, hidden)
        self.head = nn.Sequential(nn.Linear(hidden + action_dim, hidden), nn.ELU(), nn.Linear(hidden, 1))

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        *observations, action = inputs
        x = torch.cat(observations, dim=-3)
        lead = x.shape[:-3]
        z = self.encoder(x.reshape(-1, *x.shape[-3:]))
        return self.head(torch.cat([z, action.reshape(-1, action.shape[-1])], -1)).reshape(*lead, 1)


def make_policy(image_size: int, action_spec, keys: Sequence[str] = OBSERVATION_KEYS, **kwargs) -> TensorDictModule:
    """An `ImagePolicy` as a TorchRL policy (reads `keys`, writes "action") for an env with `action_spec`."""
    space = action_spec.space
    net = ImagePolicy(image_size, space.low.reshape(-1)[-action_spec.shape[-1]:].cpu(),
                      space.high.reshape(-1)[-action_spec.shape[-1]:].cpu(), keys=keys, **kwargs)
    return TensorDictModule(net, in_keys=list(keys), out_keys=["action"])


def make_stochastic_policy(image_size: int, action_spec, keys: Sequence[str] = OBSERVATION_KEYS,
                           **kwargs) -> ProbabilisticActor:
    """A stochastic image policy for on-policy RL (e.g. torchrl's ClipPPOLoss): a `ProbabilisticActor` with a
    TanhNormal over `action_spec`'s box, its loc and scale from an `ImageNormalParams` (the encoder of
    `make_policy`). Reads `keys`, writes "loc", "scale", "action" and the action's log-probability; under
    `set_exploration_type(ExplorationType.DETERMINISTIC)` the action is the squashed loc."""
    space, m = action_spec.space, action_spec.shape[-1]
    low, high = space.low.reshape(-1)[-m:].cpu(), space.high.reshape(-1)[-m:].cpu()
    params = TensorDictModule(ImageNormalParams(image_size, m, keys=keys, **kwargs), in_keys=list(keys),
                              out_keys=["loc", "scale"])
    return ProbabilisticActor(params, in_keys=["loc", "scale"], spec=action_spec, distribution_class=TanhNormal,
                              distribution_kwargs={"low": low, "high": high}, return_log_prob=True)


def make_qvalue(image_size: int, action_dim: int, keys: Sequence[str] = OBSERVATION_KEYS, **kwargs) -> ValueOperator:
    """An `ImageQValue` as a TorchRL value operator (reads `keys` and "action", writes "state_action_value"),
    the critic of torchrl's SACLoss."""
    return ValueOperator(ImageQValue(image_size, action_dim, keys=keys, **kwargs), in_keys=[*keys, "action"])


def make_value(image_size: int, keys: Sequence[str] = OBSERVATION_KEYS, **kwargs) -> ValueOperator:
    """An `ImageValue` as a TorchRL value operator (reads `keys`, writes "state_value")."""
    return ValueOperator(ImageValue(image_size, keys=keys, **kwargs), in_keys=list(keys))
