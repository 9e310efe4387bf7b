"""A trained policy back from its policy.pt (recipes/train_policy.py's, learnt in imagination, or
recipes/train_model_free.py's, PPO on the real env), ready to act on the real env: no network sizes, action
ranges or conventions to rebuild by hand."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded
from torchrl.envs import EnvBase, TransformedEnv

from acvg_rl.agents.networks import make_policy, make_stochastic_policy
from acvg_rl.config_rules import first_line
from acvg_rl.world_model.actions import ActionConvention
from acvg_rl.world_model.model_file import read_model_file
from acvg_rl.world_model.real_env import make_model_env

__all__ = ["POLICY_FILE", "LoadedPolicy", "PolicyFileError", "load_policy"]

POLICY_FILE = "policy.pt"
#: what wrote the file: a deterministic policy learnt in imagination, or PPO's stochastic one
KINDS = ("imagination", "model_free")


class PolicyFileError(ValueError):
    """A policy.pt that cannot be loaded: one line naming the file and what was expected."""


@dataclass(frozen=True)
class LoadedPolicy:
    """A policy of a policy.pt and the conventions it acts in.

    policy: a TorchRL policy reading "frame", "flow" and "goal" (the world model's convention: frames in
        [-1, 1]) and writing a normalized "action"; a model-free policy acts with its deterministic action (the
        squashed mean) unless an exploration type says otherwise (a collector's RANDOM samples).
    convention: how its normalized actions map to the robot's units (`make_model_env`).
    image_size: the frames' side in pixels.
    kind: "imagination" (recipes/train_policy.py) or "model_free" (recipes/train_model_free.py).
    record: the rest of the file (the training step, the world model's run, the real env steps, ...)."""

    policy: TensorDictModuleBase
    convention: ActionConvention
    image_size: int
    kind: str
    record: dict

    def real_env(self, env: EnvBase) -> TransformedEnv:
        """`env` (a TorchRL env with uint8 frames, e.g. `acvg_rl.control.make_goal_env(size, task_id)`) speaking
        the policy's observations and actions (`acvg_rl.world_model.make_model_env`)."""
        return make_model_env(env, self.convention, self.image_size)


def load_policy(path: str | Path, device: torch.device | str = "cpu") -> LoadedPolicy:
    """The policy in `path` (a policy.pt, or the folder holding one), read with `torch.load(weights_only=True)`.

    A missing or unreadable file, a record without a policy's entries, or weights that do not fit the network
    it describes: a `PolicyFileError` of one line."""
    given = Path(path)
    file = given / POLICY_FILE if given.is_dir() else given
    if not file.is_file():
        raise PolicyFileError(f"{given}: no {POLICY_FILE} (a folder of recipes/train_policy.py or "
                              f"recipes/train_model_free.py?)")
    try:
        record = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - whatever torch raises on a user's file, it is one line here
        raise PolicyFileError(f"{file}: cannot be loaded: {first_line(str(e)) or type(e).__name__}") from None
    if not isinstance(record, dict) or not isinstance(record.get("policy"), dict):
        what = sorted(record)[:6] if isinstance(record, dict) else type(record).__name__
        raise PolicyFileError(f"{file}: not a policy file: expected a record with a 'policy' state dict "
                              f"(recipes/train_policy.py, recipes/train_model_free.py), got {what}")
    kind = record.get("kind", "model_free" if "real_env_steps" in record else "imagination")
    if kind not in KINDS:
        raise PolicyFileError(f"{file}: kind {kind!r} is none of {KINDS}")
    try:
        size = int(record["image_size"])
        low = torch.tensor(record["action_low"], dtype=torch.float32)
        high = torch.tensor(record["action_high"], dtype=torch.float32)
        convention = _convention(record)
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyFileError(f"{file}: a bad or missing image_size, action range or convention "
                              f"({first_line(str(e))})") from None
    spec = Bounded(low, high, shape=low.shape)
    keys = tuple(record.get("keys", ("frame", "flow", "goal")))
    if kind == "model_free":
        policy = make_stochastic_policy(size, spec, keys=keys)  # torchrl's default: the deterministic action
    else:
        policy = make_policy(size, spec, keys=keys)
    try:
        policy.load_state_dict(record["policy"])
    except RuntimeError as e:
        raise PolicyFileError(f"{file}: the weights do not fit a {kind} policy at {size} px "
                              f"({first_line(str(e))})") from None
    rest = {k: v for k, v in record.items() if k not in ("policy", "value")}
    return LoadedPolicy(policy.to(device).eval(), convention, size, kind, rest)


def _convention(record: dict) -> ActionConvention:
    """The record's action convention; a policy learnt in imagination saved before it was recorded takes its
    world model's (the run the record names)."""
    convention = ActionConvention.from_record(record)
    if convention is None and record.get("run"):
        convention = ActionConvention.from_record(read_model_file(record["run"]))
    if convention is None:
        raise ValueError("no action_normalizers, and no world model run to take them from")
    return convention
