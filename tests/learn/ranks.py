# SPDX-License-Identifier: MIT
"""Run a function in K CPU processes as torchrun would (gloo; RANK, LOCAL_RANK, WORLD_SIZE, a free port on
127.0.0.1), each rank's stderr kept in a file: for the distributed tests of the world-model run and the student."""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch.multiprocessing as mp


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _entry(fn: Callable[..., None], rank: int, world: int, port: int, err: str, args: tuple[Any, ...]) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port), OMP_NUM_THREADS="1")
    fd = os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(fd, 2)
    import torch

    torch.set_num_threads(1)
    fn(rank, world, *args)


def run_ranks(fn: Callable[..., None], world: int, tmp: Path, *args: Any, timeout: float = 600.0) -> list[tuple[int | None, str]]:
    """Run ``fn(rank, world, *args)`` in ``world`` processes; per rank (exit code, stderr text). ``fn`` must be a
    module-level function (the processes are spawned)."""
    ctx = mp.get_context("spawn")
    port = free_port()
    errs = [str(tmp / f"rank{r}.stderr") for r in range(world)]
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
