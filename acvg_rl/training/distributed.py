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


#: Gradients are flattened into buckets of about this many bytes: one all_reduce per bucket instead of one per
#: parameter (a generator has ~40 tensors; on GPUs each collective's latency, not its size, dominates).
BUCKET_BYTES = 25 * 2**20


def average_gradients(parameters: list[nn.Parameter], info: DistInfo, bucket_bytes: int = BUCKET_BYTES) -> None:
    """All-reduce and average the gradients in flattened buckets, so every replica takes the same step.

    Every rank must hold gradients for the same parameters (it does: the replicas run the same graph)."""
    if not info.enabled:
        return
    grads = [p.grad for p in parameters if p.grad is not None]
    buckets: list[list[torch.Tensor]] = []
    size = 0
    for g in grads:
        if not buckets or size + g.numel() * g.element_size() > bucket_bytes or buckets[-1][0].dtype != g.dtype \
                or buckets[-1][0].device != g.device:
            buckets.append([])
            size = 0
        buckets[-1].append(g)
        size += g.numel() * g.element_size()
    for bucket in buckets:
        flat = torch.cat([g.reshape(-1) for g in bucket])
        dist.all_reduce(flat, op=dist.ReduceOp.SUM)
        flat.div_(info.world_size)
        offset = 0
        for g in bucket:
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()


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
