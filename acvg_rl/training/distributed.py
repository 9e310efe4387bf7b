"""Data-parallel helpers over torch.distributed (torchrun): gloo on CPU, NCCL on GPU."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands: its rank, the world size, and whether it is the one that writes."""

    rank: int = 0
    world_size: int = 1

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: torch.device) -> DistInfo:
    """Join the process group that torchrun describes (WORLD_SIZE > 1), else run alone."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return DistInfo(rank=dist.get_rank(), world_size=dist.get_world_size())


def broadcast_parameters(module: nn.Module, info: DistInfo) -> None:
    """Start every replica from rank 0's weights."""
    if info.enabled:
        for tensor in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(tensor.data, src=0)


def broadcast_buffers(module: nn.Module | None, info: DistInfo) -> None:
    """Give every replica rank 0's buffers (BatchNorm running statistics), as DDP does."""
    if info.enabled and module is not None:
        for tensor in module.buffers():
            dist.broadcast(tensor.data, src=0)


def average_gradients(parameters: list[nn.Parameter], info: DistInfo) -> None:
    """All-reduce and average the gradients, so every replica takes the same step."""
    if not info.enabled:
        return
    for p in parameters:
        if p.grad is not None:
            dist.all_reduce(p.grad, op=dist.ReduceOp.SUM)
            p.grad.div_(info.world_size)


def average_scalars(values: dict[str, float], info: DistInfo) -> dict[str, float]:
    """The mean over ranks of a few numbers (decisions such as the margin rule must agree)."""
    if not info.enabled or not values:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return dict(zip(values, (t / info.world_size).tolist()))


def gather_objects(obj, info: DistInfo) -> list:
    """Every rank's `obj` (e.g. RNG states, so a resumed run samples as it would have)."""
    if not info.enabled:
        return [obj]
    out = [None] * info.world_size
    dist.all_gather_object(out, obj)
    return out


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()


def shutdown(info: DistInfo) -> None:
    if info.enabled and dist.is_initialized():
        dist.destroy_process_group()
