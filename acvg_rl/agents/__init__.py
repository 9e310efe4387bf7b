"""Agents that learn in a world model's imagination: image policies and values, and their training with
torchrl's Dreamer actor and value losses."""

from acvg_rl.agents.loading import LoadedPolicy, PolicyFileError, load_policy
from acvg_rl.agents.networks import (ImageNormalParams, ImagePolicy, ImageValue, make_policy, make_stochastic_policy,
                                     make_value)

__all__ = ["ImageNormalParams", "ImagePolicy", "ImageValue", "LoadedPolicy", "PolicyFileError", "load_policy",
           "make_policy", "make_stochastic_policy", "make_value"]
