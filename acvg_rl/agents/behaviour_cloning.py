"""Behaviour cloning of logged actions: the regulariser offline RL puts beside a policy's return (TD3+BC), and
on its own the policy a log teaches with no model (hindsight goals make it goal-conditioned, as in GCSL)."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import NestedKey, TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule


class BehaviourCloningLoss(LossModule):
    """Mean squared error between a deterministic policy's action and the logged one.

    Reads the policy's observations and "logged_action" [*, m] (normalized, as the policy acts) and returns
    loss_bc, averaged over the batch and the action dimensions.
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the policy's action and of the action the log took in the same state."""

        action: NestedKey = "action"
        logged_action: NestedKey = "logged_action"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, actor_network: TensorDictModule) -> None:
        super().__init__()
        self.actor_network = actor_network

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        acted = self.actor_network(tensordict.select(*self.actor_network.in_keys).clone(False))
        err = acted.get(self.tensor_keys.action) - tensordict.get(self.tensor_keys.logged_action)
        return TensorDict(loss_bc=err.pow(2).mean(), batch_size=[])
