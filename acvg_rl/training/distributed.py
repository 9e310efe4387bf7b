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


class OverlappedGradientAverager:
    """Averages gradients over the replicas while the backward pass still runs, as DistributedDataParallel does.

    The parameters are cut into flattened buckets of about `bucket_bytes`, in reverse order (the backward
    pass reaches the last layers first). A hook on each parameter (`register_post_accumulate_grad_hook`,
    which fires once a backward has summed all of that tensor's gradient) marks it ready; when a bucket is
    complete its all_reduce starts asynchronously, so communication overlaps the rest of the backward.
    `finish()` (before the optimizer step) starts the buckets whose parameters got no gradient hook (unused
    this step), waits for all of them and writes the averages back. The replicas must hold gradients for the
    same parameters (they run the same graph). `close()` removes the hooks. A no-op when running alone.
    """

    def __init__(self, parameters: list[nn.Parameter], info: DistInfo, bucket_bytes: int = BUCKET_BYTES) -> None:
        self.info = info
        self.buckets: list[list[nn.Parameter]] = []
        self._bucket_of: dict[int, int] = {}
        self._hooks = []
        if not info.enabled:
            return
        size = 0
        for p in reversed([p for p in parameters if p.requires_grad]):
            nbytes = p.numel() * p.element_size()
            last = self.buckets[-1][0] if self.buckets else None
            if last is None or size + nbytes > bucket_bytes or last.dtype != p.dtype or last.device != p.device:
                self.buckets.append([])
                size = 0
            self.buckets[-1].append(p)
            size += nbytes
            self._bucket_of[id(p)] = len(self.buckets) - 1
            self._hooks.append(p.register_post_accumulate_grad_hook(self._on_ready))
        self._reset()

    def _reset(self) -> None:
        self._ready = [0] * len(self.buckets)
        self._launched: dict[int, tuple[torch.Tensor, list[nn.Parameter], object]] = {}
        self._stale: set[int] = set()  # a bucket whose gradients changed after its all_reduce started

    def _launch(self, b: int, async_op: bool) -> None:
        present = [p for p in self.buckets[b] if p.grad is not None]
        if not present:
            return
        flat = torch.cat([p.grad.reshape(-1) for p in present])
        work = dist.all_reduce(flat, op=dist.ReduceOp.SUM, async_op=async_op)
        self._launched[b] = (flat, present, work)

    def _on_ready(self, p: nn.Parameter) -> None:
        b = self._bucket_of[id(p)]
        if b in self._launched:  # a second backward in the same step added to it
            self._stale.add(b)
            return
        self._ready[b] += 1
        if self._ready[b] == len(self.buckets[b]):
            self._launch(b, async_op=True)

    def finish(self) -> None:
        """Wait for every bucket's all_reduce (starting the incomplete ones) and write the means back."""
        if not self.info.enabled:
            return
        for b in range(len(self.buckets)):
            if b not in self._launched:
                self._launch(b, async_op=False)
        for b in sorted(self._launched):
            flat, present, work = self._launched[b]
            if work is not None:
                work.wait()
            if b in self._stale:  # reduce what the gradients are now, not what they were at the launch
                self._launch(b, async_op=False)
                flat, present, _ = self._launched[b]
            flat.div_(self.info.world_size)
            offset = 0
            for p in present:
                p.grad.copy_(flat[offset:offset + p.numel()].view_as(p.grad))
                offset += p.numel()
        self._reset()

    def close(self) -> None:
        for h in self._hooks:
            h.remove()
        self._hooks = []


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
