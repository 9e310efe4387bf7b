"""Bucketed gradient averaging across two gloo processes equals the mean of the ranks' gradients."""

import os
import socket

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from acvg_rl.training.distributed import DistInfo, average_gradients


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, port: int, out: dict) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    torch.manual_seed(0)
    params = [torch.nn.Parameter(torch.zeros(shape)) for shape in ((3, 4), (5,), (2, 2, 2), (7,))]
    for i, p in enumerate(params):
        p.grad = torch.full_like(p, float(rank + 1) * (i + 1))  # rank 0: i+1, rank 1: 2(i+1)
    params[1].grad = None  # a parameter without gradient is left alone
    average_gradients(params, DistInfo(rank, 2), bucket_bytes=40)  # several buckets
    out[rank] = [None if p.grad is None else p.grad.clone() for p in params]
    dist.destroy_process_group()


def test_bucketed_average_equals_the_mean_over_ranks():
    with mp.Manager() as manager:
        out = manager.dict()
        mp.spawn(_worker, args=(_free_port(), out), nprocs=2, join=True)
        results = dict(out)
    for rank in (0, 1):
        grads = results[rank]
        assert grads[1] is None
        for i in (0, 2, 3):
            torch.testing.assert_close(grads[i], torch.full_like(grads[i], 1.5 * (i + 1)))
