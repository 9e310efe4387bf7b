"""Gradient averaging overlapped with the backward pass, across two gloo processes, equals the mean of the
ranks' gradients: with several buckets, an unused parameter, and a second backward in the same step."""

import os
import socket

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch import nn

from acvg_rl.training.distributed import DistInfo, OverlappedGradientAverager


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _model() -> nn.ModuleDict:
    torch.manual_seed(0)
    return nn.ModuleDict({"a": nn.Linear(3, 4), "b": nn.Linear(4, 2), "unused": nn.Linear(2, 2)})


def _local_grads(model: nn.ModuleDict, rank: int, twice: bool) -> None:
    """Rank-dependent inputs; `twice` adds a second backward (a second loss) to the same gradients."""
    x = torch.linspace(-1, 1, 15).reshape(5, 3) * (rank + 1)
    model["b"](torch.tanh(model["a"](x))).pow(2).sum().backward()
    if twice:
        model["b"](x[:, :1].expand(5, 4) * 0.5).sum().backward()


def _worker(rank: int, port: int, twice: bool, out: dict) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    model = _model()
    averager = OverlappedGradientAverager(list(model.parameters()), DistInfo(rank, 2), bucket_bytes=40)
    assert len(averager.buckets) > 2
    for step in range(2):  # the averager resets between steps
        model.zero_grad(set_to_none=True)
        _local_grads(model, rank, twice)
        averager.finish()
    out[rank] = {k: None if p.grad is None else p.grad.clone() for k, p in model.named_parameters()}
    averager.close()
    dist.destroy_process_group()


def _expected(twice: bool) -> dict:
    grads = []
    for rank in (0, 1):
        model = _model()
        _local_grads(model, rank, twice)
        grads.append({k: p.grad for k, p in model.named_parameters() if p.grad is not None})
    return {k: (grads[0][k] + grads[1][k]) / 2 for k in grads[0]}


def _run(twice: bool) -> dict:
    with mp.Manager() as manager:
        out = manager.dict()
        mp.spawn(_worker, args=(_free_port(), twice, out), nprocs=2, join=True)
        return dict(out)


def test_overlapped_average_equals_the_mean_over_ranks():
    results, expected = _run(twice=False), _expected(twice=False)
    for rank in (0, 1):
        assert results[rank]["unused.weight"] is None and results[rank]["unused.bias"] is None
        for k, g in expected.items():
            torch.testing.assert_close(results[rank][k], g, rtol=1e-6, atol=1e-7)
    assert not torch.equal(_expected(False)["a.weight"], _local_only(0)["a.weight"])  # the ranks did differ


def test_a_second_backward_after_a_bucket_started_is_averaged_too():
    results, expected = _run(twice=True), _expected(twice=True)
    for rank in (0, 1):
        for k, g in expected.items():
            torch.testing.assert_close(results[rank][k], g, rtol=1e-6, atol=1e-7)


def _local_only(rank: int) -> dict:
    model = _model()
    _local_grads(model, rank, twice=False)
    return {k: p.grad for k, p in model.named_parameters() if p.grad is not None}


def test_alone_it_changes_nothing_and_registers_no_hooks():
    model = _model()
    averager = OverlappedGradientAverager(list(model.parameters()), DistInfo())
    _local_grads(model, 0, twice=False)
    before = {k: p.grad.clone() for k, p in model.named_parameters() if p.grad is not None}
    averager.finish()
    assert not averager.buckets and not averager._hooks
    for k, g in before.items():
        assert torch.equal(dict(model.named_parameters())[k].grad, g)
