"""The world model's rollout (batched and stepwise) and its TorchRL imagination environment."""

from acvg_rl.world_model.env import ImaginationEnv, imagined_actor_policy
from acvg_rl.world_model.rollout import ACTION_MODES, WorldModel, WorldModelStep

__all__ = ["ACTION_MODES", "ImaginationEnv", "WorldModel", "WorldModelStep", "imagined_actor_policy"]
