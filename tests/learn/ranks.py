# SPDX-License-Identifier: MIT
"""Run a function in K CPU processes as torchrun would (gloo; RANK, LOCAL_RANK, WORLD_SIZE, MASTER_ADDR/PORT of a
store the test process hosts), each rank's stderr kept in a file: for the distributed tests of the world-model run
and the student; :func:`rendezvous` and :func:`rank_env` for tests that spawn their ranks themselves."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import torch.distributed as dist
import torch.multiprocessing as mp


@contextlib.contextmanager
def rendezvous(timeout_s: float = 600.0) -> Iterator[int]:
    """The port of a TCP store hosted by this process on 127.0.0.1 (bound to port 0, so the OS picks a free one)
    and held open until the block ends; the ranks join it as clients (:func:`rank_env`), as torchrun's workers
    join the store of their agent. No port is chosen, let go and bound again by a rank later, so nothing another
    test starts in between (pytest-xdist) can take it or be joined by mistake."""
    store = dist.TCPStore("127.0.0.1", 0, is_master=True, wait_for_workers=False, timeout=timedelta(seconds=timeout_s))
    try:
        yield store.port
    finally:
        del store


def rank_env(rank: int, world: int, port: int) -> dict[str, str]:
    """torchrun's environment for ``rank`` of ``world`` whose process group meets at the :func:`rendezvous` store on
    ``port`` (``TORCHELASTIC_USE_AGENT_STORE``: every rank, rank 0 too, joins that store instead of hosting one)."""
    return dict(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1",
                MASTER_PORT=str(port), TORCHELASTIC_USE_AGENT_STORE="True")


def _entry(fn: Callable[..., None], rank: int, world: int, port: int, err: str, args: tuple[Any, ...]) -> None:
    os.environ.update(rank_env(rank, world, port), OMP_NUM_THREADS="1")
    fd = os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(fd, 2)
    import torch

    torch.set_num_threads(1)
    fn(rank, world, *args)


def run_ranks(fn: Callable[..., None], world: int, tmp: Path, *args: Any, timeout: float = 600.0) -> list[tuple[int | None, str]]:
    """Run ``fn(rank, world, *args)`` in ``world`` processes; per rank (exit code, stderr text). ``fn`` must be a
    module-level function (the processes are spawned)."""
    ctx = mp.get_context("spawn")
    errs = [str(tmp / f"rank{r}.stderr") for r in range(world)]
    with rendezvous(timeout) as port:
        procs = [ctx.Process(target=_entry, args=(fn, r, world, port, errs[r], args)) for r in range(world)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(timeout)
        for p in procs:
            if p.is_alive():  # a hang: stop it, report exit code None
                p.kill()
                p.join()
    return [(p.exitcode if p.exitcode is not None else None, Path(e).read_text() if Path(e).exists() else "")
            for p, e in zip(procs, errs)]
