"""Agents that learn in a world model's imagination: image policies and values, and their training with
torchrl's Dreamer actor and value losses, behaviour cloning of a log's actions; the Q critic of the model-free SAC
baseline."""

from acvg_rl.agents.behaviour_cloning import BehaviourCloningLoss
from acvg_rl.agents.loading import LoadedPolicy, PolicyFileError, load_policy
from acvg_rl.agents.networks import (ImageNormalParams, ImagePolicy, ImageQValue, ImageValue, make_policy, make_qvalue,
                                     make_stochastic_policy, make_value)

__all__ = ["BehaviourCloningLoss", "ImageNormalParams", "ImagePolicy", "ImageQValue", "ImageValue", "LoadedPolicy", "PolicyFileError",
           "load_policy", "make_policy", "make_qvalue", "make_stochastic_policy", "make_value"]
