"""Network health: is every path of the world model alive, and do the actions reach the predicted frames?

A generator can score well against copy-last while its motion path is silent (ReLU units that see only the
zero regions of a flow map never fire nor learn) and while it ignores its actions. These measures make that
visible, in the training logs (`Trainer`, every `health_every` steps) and in tests:

- per block (motion encoder, ConvLSTM, content encoder, combination, fusion, decoder; the actor): the share
  of exactly-zero activations, the share of dead channels (zero at every position of every sample and step),
  and the mean |activation|;
- action sensitivity: the mean |d frames / d future actions| of a rollout with given actions, and the mean
  absolute difference between the frames predicted with every future action at +delta and at -delta.
"""

from __future__ import annotations

from collections import defaultdict

import torch
from tensordict import TensorDictBase
from torch import nn


def generator_blocks(world_model: nn.Module) -> dict[str, nn.Module]:
    """The named blocks whose outputs are measured: every motion path's encoder and ConvLSTM, the content
    encoder, combination, skip fusion and decoder (when the generator has them), and the actor's conv."""
    gen = world_model.generator
    blocks: dict[str, nn.Module] = {}
    for name, path in getattr(gen, "motion", {}).items():
        blocks[f"motion_{name}_encoder"] = path.encoder
        blocks[f"motion_{name}_convlstm"] = path.lstm
    for name in ("content", "combination", "fusion", "decoder"):
        if hasattr(gen, name):
            blocks[name] = getattr(gen, name)
    if getattr(world_model, "actor", None) is not None:
        blocks["actor_conv"] = world_model.actor.conv
    return blocks


def _main_output(output) -> torch.Tensor:
    # Encoders return (bottleneck, skips); the ConvLSTM (out, *state); fusion a list of scales.
    if isinstance(output, (tuple, list)):
        output = output[0]
    return output


@torch.no_grad()
def activation_stats(world_model: nn.Module, context: TensorDictBase, horizon: int,
                     action_mode: str = "fixed") -> dict[str, float]:
    """Roll out from `context` ([B, K]) and measure every block's output: keys `<block>/zero_fraction`,
    `<block>/dead_channels` and `<block>/mean_abs`."""
    outputs: dict[str, list[torch.Tensor]] = defaultdict(list)
    hooks = [block.register_forward_hook(lambda m, i, o, name=name: outputs[name].append(_main_output(o).float()))
             for name, block in generator_blocks(world_model).items()]
    try:
        world_model.rollout(context, horizon, action_mode=action_mode)
    finally:
        for h in hooks:
            h.remove()
    stats = {}
    for name, outs in outputs.items():
        x = torch.stack([o for o in outs if o.shape == outs[0].shape])  # [calls, B, C, ...]
        channels = x.transpose(0, 2).flatten(1)  # [C, everything else]
        stats[f"{name}/zero_fraction"] = (x == 0).float().mean().item()
        stats[f"{name}/dead_channels"] = (channels == 0).all(1).float().mean().item()
        stats[f"{name}/mean_abs"] = x.abs().mean().item()
    return stats


def action_sensitivity(world_model: nn.Module, context: TensorDictBase, horizon: int,
                       delta: float = 1.0) -> dict[str, float]:
    """How much the predicted frames depend on the future actions given to the model.

    Returns `action_grad` (mean |d mean(frames) / d a_t| over the batch, steps and action dimensions, with the
    future actions held at the last observed one) and `action_effect` (mean |frames(+delta) - frames(-delta)|,
    frames in [-1, 1], every future action set to +delta or -delta). Both are 0 for a model without actions.
    """
    if not getattr(world_model, "action_conditioned", False):
        return {"action_grad": 0.0, "action_effect": 0.0}
    held = context.get("action")[:, -1:].expand(-1, horizon, -1).detach().clone().requires_grad_(True)
    with torch.enable_grad():
        frames = world_model.rollout(context, horizon, action_mode="given", future_actions=held).get("frame")
        (grad,) = torch.autograd.grad(frames.float().mean(), held)
    with torch.no_grad():
        plus = world_model.rollout(context, horizon, "given", future_actions=torch.full_like(held, delta))
        minus = world_model.rollout(context, horizon, "given", future_actions=torch.full_like(held, -delta))
        effect = (plus.get("frame") - minus.get("frame")).abs().float().mean().item()
    return {"action_grad": grad.abs().mean().item(), "action_effect": effect}


def network_health(world_model: nn.Module, context: TensorDictBase, horizon: int) -> dict[str, float]:
    """activation_stats and action_sensitivity in one dict (the model's train/eval mode is left as found;
    no parameter receives a gradient)."""
    params = [p for p in world_model.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        return {**activation_stats(world_model, context, horizon), **action_sensitivity(world_model, context, horizon)}
    finally:
        for p in params:
            p.requires_grad_(True)


def gradient_norms(world_model: nn.Module) -> dict[str, float]:
    """The gradient norm of each block's parameters after a backward pass (blocks without one are left out)."""
    norms = {}
    for name, block in generator_blocks(world_model).items():
        grads = [p.grad.float().norm() for p in block.parameters() if p.grad is not None]
        if grads:
            norms[f"{name}/grad_norm"] = torch.stack(grads).norm().item()
    return norms
