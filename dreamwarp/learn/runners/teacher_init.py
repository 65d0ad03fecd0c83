# SPDX-License-Identifier: MIT
"""``train-teacher --init-from FILE``: a new run that continues a teacher from its continuation export.

A GPU lease brings back at most a few files of 16 MiB; a training checkpoint of the default networks (optimiser
moments, env state, both networks in float32) is over 100 MiB. ``dreamwarp export --with-critic`` writes what going on
needs (:mod:`~dreamwarp.learn.runners.teacher_export`): the actor, the critic, both observation normalisers, the
run's config and its PPO iteration (and, with ``--with-optimizer``, Adam's state). A run started with ``--init-from``
(docs/training.md#continuing-a-run-from-an-export):

* takes the export's config (network, task, data, object, PPO settings); on the command line only the settings a
  ``--resume`` may change (:data:`~dreamwarp.learn.runners.run_settings.RESUMABLE`: iterations, device, time limit,
  save interval / clock, compile) and the data and assets paths (the next machine has them elsewhere) may be given,
  any other flag that differs is refused, naming it;
* starts at the export's iteration (``--iterations`` is the total target, as for ``--resume``), with the exported
  weights and normaliser statistics, and Adam's state when the file has it (else a fresh Adam, which warms again
  within a few updates: tests/learn/test_teacher_init.py measures how closely the continued run tracks the one that
  never stopped);
* restarts every episode from reset with fresh random streams (the env's state is not exported).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from dreamwarp.config_io import ConfigError
from dreamwarp.errors import UserError
from dreamwarp.learn.runners.checkpoint import CheckpointError
from dreamwarp.learn.runners.run_settings import (
    PATH_FIELDS,
    RESUMABLE,
    ResumeConflictError,
)
from dreamwarp.learn.runners.teacher_export import read_exported_teacher

# fields an --init-from run may set besides RESUMABLE ones: the data and assets live elsewhere on another machine
MOVABLE = ("data", "assets")


def init_config(path: str | Path, given: dict[str, Any], *, flags: dict[str, str] | None = None) -> Any:
    """The TeacherRunConfig a run started from the continuation export ``path`` trains with: the export's config with
    the caller's explicit settings ``given`` (dotted field -> value) where they are :data:`RESUMABLE` or
    :data:`MOVABLE`; any other given setting that differs from the export's is a :class:`ResumeConflictError`."""
    from dreamwarp.learn.runners.teacher import (
        TeacherRunConfig,
        _flag,
        config_conflicts,
    )

    state = _read(path)
    try:
        cfg = TeacherRunConfig.from_dict(state["config"], where=Path(path))
    except ConfigError as e:
        raise CheckpointError(f"{path}: its config does not read ({e})") from e
    free = set(RESUMABLE) | set(MOVABLE)
    conflicts = config_conflicts(cfg, given, free, PATH_FIELDS)
    if conflicts:
        shown = "; ".join(f"{_flag(k, flags)} {new!r} (the export has {old!r})" for k, old, new in conflicts)
        raise ResumeConflictError(f"--init-from {path} continues that run with its own settings and cannot change {shown}: "
                                  "drop the flag, or train a new teacher without --init-from")
    cfg = dataclasses.replace(cfg, **{k: given[k] for k in free if given.get(k) is not None})
    if cfg.iterations <= int(state["iteration"]):
        raise UserError(f"--init-from {path}: the export is at iteration {int(state['iteration'])}, past --iterations "
                        f"{cfg.iterations}: nothing to train (pass --iterations above {int(state['iteration'])})")
    return cfg


def _read(path: str | Path) -> dict[str, Any]:
    state = read_exported_teacher(path)
    if "critic" not in state or "iteration" not in state:
        raise CheckpointError(f"{path}: an exported teacher without its critic and iteration: --init-from needs a "
                              "continuation export (`dreamwarp export CKPT --with-critic --out FILE`)")
    return state


def apply_init(alg: Any, path: str | Path) -> int:
    """Load the continuation export ``path`` into the PPO algorithm ``alg`` (its policy's actor, critic and normalisers
    as float32, Adam's state when the file has one) and set ``alg.iteration`` to the export's; returns that iteration.
    A file whose networks do not fit ``alg.policy`` is a :class:`CheckpointError` naming it."""
    state = _read(path)
    policy = alg.policy
    full = policy.state_dict()
    given = {**state["policy"], **state["critic"]}
    if set(given) != set(full):
        raise CheckpointError(f"{path}: its networks do not fit this run's (missing {sorted(set(full) - set(given))[:5]}, "
                              f"unexpected {sorted(set(given) - set(full))[:5]})")
    bad = [k for k, v in given.items() if tuple(v.shape) != tuple(full[k].shape)]
    if bad:
        raise CheckpointError(f"{path}: entry {bad[0]} has shape {tuple(given[bad[0]].shape)}, this run's network needs "
                              f"{tuple(full[bad[0]].shape)}")
    device = next(policy.parameters()).device
    policy.load_state_dict({k: v.to(device=device, dtype=full[k].dtype) for k, v in given.items()})
    if "optimizer" in state:
        try:
            alg.optimizer.load_state_dict(state["optimizer"])
        except (KeyError, ValueError, RuntimeError) as e:
            raise CheckpointError(f"{path}: its optimiser state does not fit this run's ({type(e).__name__})") from e
    alg.iteration = int(state["iteration"])
    return alg.iteration
