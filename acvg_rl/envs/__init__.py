"""The embedded world: EgoCorridor, a first-person robot camera as a gymnasium env, and its scripted
controller. Importing this package registers ``acvg_rl/EgoCorridor-v0`` and the goal task
``acvg_rl/EgoCorridorGoal-v0`` (reach a goal shown as a picture; its step budget is the env's own) and
``acvg_rl/EgoCorridorTurnGoal-v0`` (the goal out of sight around a junction, pedestrians crossing).
It knows nothing of episodes or datasets: `acvg_rl.data.recorder` turns its runs into data."""

import gymnasium as gym

from acvg_rl.envs.controller import ScriptedController
from acvg_rl.envs.ego_corridor import EGO_CORRIDOR_ID, MAX_ANGULAR_VELOCITY, MAX_LINEAR_VELOCITY, EgoCorridorEnv
from acvg_rl.envs.floor_plan import FloorPlan
from acvg_rl.envs.goal_task import EGO_CORRIDOR_GOAL_ID, EgoCorridorGoalEnv, NoRouteError
from acvg_rl.envs.renderer import Renderer, cast_rays
from acvg_rl.envs.turn_goal_task import EGO_CORRIDOR_TURN_GOAL_ID, EgoCorridorTurnGoalEnv

if EGO_CORRIDOR_ID not in gym.registry:
    gym.register(id=EGO_CORRIDOR_ID, entry_point="acvg_rl.envs.ego_corridor:EgoCorridorEnv", max_episode_steps=1000)
if EGO_CORRIDOR_GOAL_ID not in gym.registry:
    gym.register(id=EGO_CORRIDOR_GOAL_ID, entry_point="acvg_rl.envs.goal_task:EgoCorridorGoalEnv")
if EGO_CORRIDOR_TURN_GOAL_ID not in gym.registry:
    gym.register(id=EGO_CORRIDOR_TURN_GOAL_ID, entry_point="acvg_rl.envs.turn_goal_task:EgoCorridorTurnGoalEnv")

__all__ = [
    "EGO_CORRIDOR_GOAL_ID",
    "EGO_CORRIDOR_ID",
    "EGO_CORRIDOR_TURN_GOAL_ID",
    "MAX_ANGULAR_VELOCITY",
    "MAX_LINEAR_VELOCITY",
    "EgoCorridorEnv",
    "EgoCorridorGoalEnv",
    "EgoCorridorTurnGoalEnv",
    "FloorPlan",
    "NoRouteError",
    "Renderer",
    "ScriptedController",
    "cast_rays",
]
