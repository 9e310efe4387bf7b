"""The compared models, built from the same blocks, plus two parameter-free references.

  acvg      ACVG generator ([o_t, a_t] motion path) + actor            (paper)
  acvg_fa   ACVG generator, future actions held at a_{K-1}, no actor   (paper's ACVG-fa ablation)
  acpnet    a_t tiled and joined with the image x_t at the content path's input, held action (Sarkar et al. 2023)
  vanet     velocity o_t and acceleration o_t - o_{t-1} paths, no action (Sarkar et al. 2021)
  mcnet     its own network, `acvg_rl.models.mcnet.MCNet`              (Villegas et al. 2017)
  copy_last x~_{t+1} = x_t
  linear    x~_{t+1} = clip(x_t + o_t, -1, 1)
"""

from __future__ import annotations

from typing import Any

import torch

from acvg_rl.models.generator import FramePredictor

#: Generator kwargs that make each learned `Generator` variant (the rest are shared architecture kwargs);
#: mcnet is its own network (acvg_rl/models/mcnet.py).
GENERATOR_VARIANTS: dict[str, dict[str, Any]] = {
    "acvg": {"action_path": "motion", "motion_inputs": ("velocity",)},
    "acvg_fa": {"action_path": "motion", "motion_inputs": ("velocity",)},
    # The ACVG paper (line 185): ACPNet "used similar augmentation of action with the image x_t".
    "acpnet": {"action_path": "content", "action_join": "input", "motion_inputs": ("velocity",)},
    "vanet": {"action_path": "none", "motion_inputs": ("velocity", "acceleration")},
}


class _ParameterFree(FramePredictor):
    action_conditioned = False
    latent_shape = None

    def __init__(self, image_size: int = 64, action_dim: int = 2, image_channels: int = 3) -> None:
        super().__init__()
        self.image_size, self.action_dim, self.image_channels = int(image_size), int(action_dim), int(image_channels)

    @property
    def state_names(self) -> tuple[str, ...]:
        return ()

    def init_state(self, batch: int, device=None, dtype=None) -> tuple[torch.Tensor, ...]:
        return ()

    def observe(self, frame, flow, action, state):
        return ()


class CopyLast(_ParameterFree):
    """Repeat the current frame: the zero-motion reference."""

    def step(self, frame, flow, action, state):
        return frame.clone(), None, ()


class LinearExtrapolation(_ParameterFree):
    """Constant pixel velocity: x_t + o_t, clipped to the frame range. In a rollout o_t is the model's own
    last flow, so after the context it keeps adding o_{K-1}."""

    def step(self, frame, flow, action, state):
        return (frame + flow).clamp(-1.0, 1.0), None, ()
