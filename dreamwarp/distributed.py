# SPDX-License-Identifier: MIT
"""Multi-process training under ``torchrun``: one simulator per rank, synchronous gradients.

``torchrun --nproc-per-node K train/teacher.py ...`` starts K processes with ``RANK``,
``LOCAL_RANK`` and ``WORLD_SIZE`` set. :func:`setup` joins the process group (NCCL on GPUs, gloo
on the CPU) and picks ``cuda:$LOCAL_RANK``; every rank runs its own HoiEnv with its own seed;
after each backward pass :func:`all_reduce_gradients` averages the gradients (one flat all-reduce),
so all ranks apply the same update, and :class:`~dreamwarp.models.normalization.ObservationNormalizer`
merges observation statistics across ranks. Rank 0 alone writes checkpoints and logs.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: str = "cpu"

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def setup(device: str) -> DistContext:
    """Join the torchrun process group if ``WORLD_SIZE`` > 1; the device becomes ``cuda:LOCAL_RANK``."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistContext(device=device)
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    cuda = device.startswith("cuda")
    if cuda:
        device = f"cuda:{local}"
        torch.cuda.set_device(local)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    return DistContext(rank, world, local, device)


def broadcast_module(module: nn.Module, src: int = 0) -> None:
    """Make every rank's parameters and buffers equal to rank ``src``'s."""
    if not is_distributed():
        return
    for t in list(module.parameters()) + list(module.buffers()):
        dist.broadcast(t.data, src)


def all_reduce_gradients(params: Iterable[torch.Tensor]) -> None:
    """Average gradients over ranks with one flat all-reduce (parameters without grad are skipped)."""
    if not is_distributed():
        return
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    flat /= dist.get_world_size()
    offset = 0
    for g in grads:
        n = g.numel()
        g.copy_(flat[offset : offset + n].view_as(g))
        offset += n


def all_reduce_moments(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Count [], mean [D] and (biased) variance [D] of rows x [n, D] pooled over all ranks (no host sync)."""
    d = x.shape[1]
    packed = torch.cat([torch.full((1,), float(x.shape[0]), dtype=x.dtype, device=x.device), x.sum(0), (x * x).sum(0)])
    dist.all_reduce(packed, op=dist.ReduceOp.SUM)
    n = packed[0]
    mean = packed[1 : 1 + d] / n
    var = (packed[1 + d :] / n - mean * mean).clamp_min(0.0)
    return n, mean, var


def cleanup() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
