"""The ACVG world model (batched rollout and stepwise API, one step module) and its TorchRL imagination env."""

from acvg_rl.world_model.build import build_world_model
from acvg_rl.world_model.env import ImaginationEnv, imagined_actor_policy
from acvg_rl.world_model.model import ACTION_MODES, ACVGWorldModel
from acvg_rl.world_model.step import WorldModelStep

__all__ = ["ACTION_MODES", "ACVGWorldModel", "ImaginationEnv", "WorldModelStep", "build_world_model",
           "imagined_actor_policy"]
