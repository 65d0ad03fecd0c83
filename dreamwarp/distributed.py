# SPDX-License-Identifier: MIT
"""Multi-process training under ``torchrun``: one simulator per rank, synchronous gradients.

``torchrun --nproc-per-node K train/teacher.py ...`` starts K processes with ``RANK``,
``LOCAL_RANK`` and ``WORLD_SIZE`` set. :func:`setup` joins the process group (NCCL on GPUs, gloo
on the CPU) and picks ``cuda:$LOCAL_RANK``; every rank runs its own HoiEnv with its own seed;
after each backward pass :func:`all_reduce_gradients` averages the gradients (one flat all-reduce),
so all ranks apply the same update, and :class:`~dreamwarp.models.normalization.ObservationNormalizer`
merges observation statistics across ranks. Rank 0 alone writes checkpoints and logs.

:func:`shard` gives each rank its share of the clips (or recorded envs); :func:`stop_together` makes an exception on
one rank stop every rank with that error (through the process group's store, also while the others wait in a
collective that the failed rank will never join).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import TypeVar

import torch
import torch.distributed as dist
from torch import nn

T = TypeVar("T")
ERROR_KEY = "dreamwarp/error"  # "<exit code>|<message>" of the first rank that failed
_FAILED_KEY = "dreamwarp/failed"  # ranks that failed (the first one writes ERROR_KEY)
_ACK_KEY = "dreamwarp/error_seen"  # ranks that read ERROR_KEY
POLL_S = 0.5  # how often each rank's watcher reads the store
ACK_WAIT_S = 10.0  # how long the failed rank waits for the others to read its error before it exits
# exceptions the command line shows as one line with exit status 2 (dreamwarp.cli._user_errors): bad input
_INPUT_ERRORS = (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError)


class OtherRankError(RuntimeError):
    """Another rank failed; the message is its error (this rank stopped with it)."""


class OtherRankInputError(OtherRankError, ValueError):
    """Another rank stopped on bad input (shown as one line, exit status 2, as that rank's own error)."""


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
    """End the process group: every rank waits for the others first (a rank tearing down its group while another
    still uses it can abort in C++: "terminate called without an active exception")."""
    if dist.is_available() and dist.is_initialized():
        if dist.get_world_size() > 1:
            dist.barrier()
        dist.destroy_process_group()


def shard(items: Sequence[T], ctx: DistContext, what: str = "clips") -> list[T]:
    """Rank ``ctx.rank``'s share of ``items``: every ``world_size``-th one from its rank (all of them for one
    process). A ValueError when there are fewer items than ranks (a rank would have nothing to train on)."""
    if ctx.world_size == 1:
        return list(items)
    if len(items) < ctx.world_size:
        raise ValueError(f"{len(items)} {what} for {ctx.world_size} ranks: each rank needs at least one (use fewer "
                         f"processes, or more {what})")
    return list(items[ctx.rank :: ctx.world_size])


def all_reduce_mean(values: dict[str, float], device: str | torch.device = "cpu") -> dict[str, float]:
    """Means over ranks of host scalars with the same keys on every rank (one all-reduce); unchanged for one process."""
    if not is_distributed() or not values:
        return dict(values)
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return dict(zip(keys, (t / dist.get_world_size()).tolist()))


def barrier() -> None:
    if is_distributed():
        dist.barrier()


def _exit_code(e: BaseException) -> int:
    return 2 if isinstance(e, _INPUT_ERRORS) else 1


def _one_line(e: BaseException) -> str:
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0] if text else ''}".rstrip(": ")


@contextlib.contextmanager
def stop_together(poll_s: float = POLL_S) -> Iterator[None]:
    """Under torchrun, an exception on one rank stops every rank with that error (a no-op for one process).

    The first rank that fails writes ``"<code>|<message>"`` to the process group's store, waits (up to
    :data:`ACK_WAIT_S`) until the others have read it and re-raises. Every other rank has a watcher thread reading
    the store every ``poll_s``: it prints ``error: <message>`` and ends its process with the same exit status (2 for
    bad input, else 1) at once, also when the main thread waits in a collective that will never complete (NCCL would
    wait for its timeout); a rank that fails itself meanwhile raises :class:`OtherRankError` with the first error."""
    if not is_distributed():
        yield
        return
    store = dist.distributed_c10d._get_default_store()
    rank, world = dist.get_rank(), dist.get_world_size()
    done = threading.Event()

    def watch() -> None:
        while not done.wait(poll_s):
            try:
                if not store.check([ERROR_KEY]):
                    continue
                code, _, message = store.get(ERROR_KEY).decode().partition("|")
            except Exception:  # noqa: BLE001 - the store's host (rank 0, outside torchrun) has exited
                if done.wait(5.0):  # ... because the run ended (this rank is leaving too)
                    return
                sys.stderr.write(f"error: rank {rank}: lost the process group's store (another rank exited)\n")
                sys.stderr.flush()
                os._exit(1)
            if done.is_set():  # the main thread is handling an error of its own
                return
            sys.stderr.write(f"error: {message}\n")
            sys.stderr.flush()
            with contextlib.suppress(Exception):
                store.add(_ACK_KEY, 1)
            os._exit(int(code))

    watcher = threading.Thread(target=watch, name="dreamwarp-stop-together", daemon=True)
    watcher.start()
    try:
        yield
    except Exception as e:
        done.set()
        if store.add(_FAILED_KEY, 1) == 1:  # the first rank to fail: the others stop with its error
            store.set(ERROR_KEY, f"{_exit_code(e)}|rank {rank} of {world} failed: {_one_line(e)}")
            deadline = time.monotonic() + ACK_WAIT_S
            while store.add(_ACK_KEY, 0) < world - 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            raise
        store.wait([ERROR_KEY])
        code, _, first = store.get(ERROR_KEY).decode().partition("|")
        store.add(_ACK_KEY, 1)
        raise (OtherRankInputError if code == "2" else OtherRankError)(first) from e
    finally:
        done.set()
        # the watcher may be inside a store call: let it leave before the process group (and its store) is torn
        # down, else the exit can abort in C++ ("terminate called without an active exception")
        watcher.join(timeout=poll_s + 10.0)
