# SPDX-License-Identifier: MIT
"""Atomic checkpoints, the resolved config beside them, run folders, and RNG capture for exact resumption.

A checkpoint is one ``torch.save`` dict written to ``<name>.tmp`` in the target folder, flushed,
fsynced and renamed over the target with ``os.replace`` (atomic on POSIX), so a crash leaves either
the old file or the new one, never half of one (a kill mid-write leaves a stale ``.tmp``, removed by
:func:`clean_stale_tmp` on the next start). ``config.json`` (the resolved run config) is written the
same way, and every checkpoint carries the same config in its ``config`` entry. Reading checks the
zip archive's CRCs before unpickling, so a truncated or bit-flipped file is a :class:`CheckpointError`
naming the file, and :func:`load_latest_good` falls back from a corrupt newest checkpoint to the
newest good one. :func:`prepare_run_folder` refuses to start a run in a folder that already holds one
(``overwrite`` moves it aside to ``RUN.old-<UTC time>``) and to resume from a folder without a
checkpoint. :func:`rng_state` / :func:`set_rng_state` capture Python, NumPy and torch (CPU + every
CUDA device) generators so ``--resume`` continues with the same random stream.

Policy runs (teacher, generalist, student) keep a series ``model_<iteration>.pt``; a world-model run keeps
one ``checkpoint.pt`` that each save replaces (``prepare_run_folder(..., checkpoint_name=WM_CHECKPOINT)``).
Both are written by :func:`save_checkpoint` and read by :func:`load_checkpoint` with the same guarantees.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import random
import re
import zipfile
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamwarp.config_io import config_to_dict, save_config_json  # noqa: F401 - config_to_dict re-exported

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1
_NAME = re.compile(r"^model_(\d+)\.pt$")
TMP_SUFFIX = ".tmp"
CONFIG_NAME = "config.json"
WM_CHECKPOINT = "checkpoint.pt"  # the one checkpoint of a world-model run
_RUN_NAMES = (CONFIG_NAME, WM_CHECKPOINT, "metrics.jsonl")  # with model_*.pt and TensorBoard events: what makes a run


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used (truncated, corrupt, not a dreamwarp checkpoint, or not of
    this run); the message names the file and what is wrong."""


class RunExistsError(FileExistsError):
    """The output folder already holds a run and neither resume nor overwrite was asked for."""


class NoCheckpointError(FileNotFoundError):
    """``--resume`` of a folder that holds no checkpoint."""


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + TMP_SUFFIX)
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Atomically write ``state`` (plus the format version) to ``path``."""
    path = Path(path)
    payload = {"format": CHECKPOINT_FORMAT, **state}
    _atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device | None = "cpu", *, verify: bool = True,
                    allow_unversioned: bool = False) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`: a clear :class:`CheckpointError` naming the
    file for a truncated, corrupt (zip CRC mismatch, checked first when ``verify``) or foreign file.
    ``allow_unversioned`` also accepts a dict without ``format`` (world-model checkpoints written before the
    format entry; the caller checks their keys with :func:`require_keys`)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    if verify:
        try:
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise CheckpointError(f"{path}: truncated or not a checkpoint ({_one_line(e)}; size {path.stat().st_size} bytes)") from e
        if bad is not None:
            raise CheckpointError(f"{path}: corrupt checkpoint (CRC mismatch in its entry {bad})")
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, AttributeError, ImportError,
            ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: unreadable checkpoint ({type(e).__name__}: {_one_line(e)})") from e
    if isinstance(state, dict) and allow_unversioned and "format" not in state:
        return state
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a dreamwarp checkpoint (format {CHECKPOINT_FORMAT})")
    return state


def require_keys(state: dict[str, Any], path: str | Path, *keys: str) -> None:
    """CheckpointError naming the file when a checkpoint lacks entries a loader needs."""
    missing = [k for k in keys if k not in state]
    if missing:
        raise CheckpointError(f"{path}: checkpoint has no {', '.join(missing)} entr{'y' if len(missing) == 1 else 'ies'} "
                              f"(has {', '.join(sorted(state))})")


def load_latest_good(folder: str | Path, map_location: str | torch.device | None = "cpu",
                     require: tuple[str, ...] = (), *, move_corrupt: bool = True) -> tuple[Path, dict[str, Any]] | None:
    """The newest checkpoint of ``folder`` that reads (and has the ``require``d entries), with its state;
    corrupt newer ones are skipped with a warning naming them and the fallback, and (``move_corrupt``)
    renamed to ``<name>.corrupt``. None when the folder holds no checkpoint; CheckpointError when none
    of them reads."""
    found = checkpoints(folder)
    errors = []
    for path in reversed(found):
        try:
            state = load_checkpoint(path, map_location)
            require_keys(state, path, *require)
        except FileNotFoundError:  # renamed meanwhile by another rank's fallback
            continue
        except CheckpointError as e:
            errors.append(str(e))
            if move_corrupt:
                aside = path.with_name(path.name + ".corrupt")
                os.replace(path, aside)
                log.warning("%s: moved aside to %s; falling back to the previous checkpoint", e, aside.name)
            else:
                log.warning("%s: falling back to the previous checkpoint", e)
            continue
        if errors:
            log.warning("resuming from %s, the newest good checkpoint of %s", path.name, folder)
        return path, state
    if errors:
        raise CheckpointError(f"no readable checkpoint in {folder}: " + "; ".join(errors))
    return None


def _one_line(e: BaseException) -> str:
    from dreamwarp.errors import one_line

    return one_line(e)


def save_config(folder: str | Path, config: Any, name: str = "config.json") -> Path:
    """Atomically write the resolved config as JSON in ``folder``."""
    return save_config_json(Path(folder) / name, config)


def load_config(folder: str | Path, name: str = "config.json") -> dict[str, Any]:
    """The raw dict of ``folder``'s config file (:func:`dreamwarp.config_io.load_config_json` reads it into its dataclass)."""
    return json.loads((Path(folder) / name).read_text())


def checkpoint_path(folder: str | Path, iteration: int) -> Path:
    return Path(folder) / f"model_{iteration:06d}.pt"


def checkpoints(folder: str | Path) -> list[Path]:
    """Every ``model_<iteration>.pt`` of ``folder``, oldest iteration first (empty if none or no folder)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        m = _NAME.match(p.name)
        if m is not None:
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The ``model_<iteration>.pt`` with the highest iteration in ``folder`` (None if there is none)."""
    found = checkpoints(folder)
    return found[-1] if found else None


def clean_stale_tmp(folder: str | Path) -> list[Path]:
    """Remove the ``*.tmp`` files an interrupted atomic write left in ``folder``; returns them."""
    folder = Path(folder)
    stale = sorted(p for p in folder.iterdir() if p.is_file() and p.name.endswith(TMP_SUFFIX)) if folder.is_dir() else []
    for p in stale:
        p.unlink()
        log.info("removed %s, left by an interrupted save", p)
    return stale


def run_files(folder: str | Path) -> list[str]:
    """Names of the files in ``folder`` that make it a run: config.json, checkpoints (model_*.pt, a world
    model's checkpoint.pt), metrics.jsonl, TensorBoard events."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir()
                  if p.name in _RUN_NAMES or _NAME.match(p.name) or p.name.startswith("events.out.tfevents"))


def prepare_run_folder(out: str | Path, *, resume: bool = False, overwrite: bool = False, write: bool = True,
                       checkpoint_name: str | None = None) -> Path | None:
    """Check (and with ``write`` set up) the folder of a training run; returns where an old run was moved.

    * ``resume``: the folder must hold a checkpoint (:class:`NoCheckpointError` otherwise): a ``model_*.pt``,
      or the file ``checkpoint_name`` of a run that keeps one checkpoint (a world model's ``checkpoint.pt``);
    * neither: a folder that already holds a run is refused (:class:`RunExistsError`); a folder whose run files
      hold no checkpoint (config.json, metrics of a run stopped before its first save) is not a run: a fresh start
      removes those files;
    * ``overwrite``: such a folder is renamed to a sibling ``<name>.old-<UTC time>`` first (logged).

    Stale ``.tmp`` files of an interrupted save are removed. ``write=False`` only checks (ranks > 0).
    """
    out = Path(out)
    if resume and overwrite:
        raise ValueError("--resume continues the run in the folder, --overwrite moves it aside: pass one of them")
    if out.exists() and not out.is_dir():
        raise RunExistsError(f"{out}: exists and is a file, not a run folder")
    has_checkpoint = (out / checkpoint_name).is_file() if checkpoint_name is not None else bool(checkpoints(out))
    if resume:
        if not has_checkpoint:
            held = run_files(out)
            why = ("no such folder" if not out.exists() else f"it holds {', '.join(held)}: a run that never saved; start it "
                   "again without --resume" if held else "it holds no run files")
            what = checkpoint_name if checkpoint_name is not None else "model_*.pt checkpoint"
            raise NoCheckpointError(f"--resume: {out} has no {what} to resume from ({why})")
        if write:
            clean_stale_tmp(out)
        return None
    found = run_files(out)
    if found and not has_checkpoint and not any(_NAME.match(n) or n == WM_CHECKPOINT for n in found):
        # a run that never saved (stopped before its first checkpoint: bad settings, a kill): nothing to keep
        if write:
            for name in found:
                (out / name).unlink()
            log.warning("%s held %s of a run that never saved a checkpoint: starting afresh", out, ", ".join(found))
        found = []
    moved = None
    if found:
        if not overwrite:
            shown = ", ".join(found[:4]) + (f" and {len(found) - 4} more" if len(found) > 4 else "")
            raise RunExistsError(f"{out} already holds a run ({shown}): continue it with --resume, move it aside with "
                                 "--overwrite, or choose another --out")
        if write:
            stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
            moved = out.with_name(f"{out.name}.old-{stamp}")
            k = 1
            while moved.exists():
                moved, k = out.with_name(f"{out.name}.old-{stamp}-{k}"), k + 1
            os.replace(out, moved)
            log.warning("--overwrite: moved the old run %s aside to %s", out, moved)
    if write:
        out.mkdir(parents=True, exist_ok=True)
        clean_stale_tmp(out)
    return moved


def rng_state() -> dict[str, Any]:
    """Every global generator the training loop draws from."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def set_rng_state(state: dict[str, Any], device: str | torch.device | None = None) -> None:
    """Restore what :func:`rng_state` captured. Generators a state lacks are left alone: a world-model
    checkpoint written before format 1 holds only torch's CPU state and the CUDA state of its ``device``."""
    if "python" in state:
        random.setstate(state["python"])
    if "numpy" in state:
        np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    cuda = state.get("cuda")
    if cuda is None or not torch.cuda.is_available():
        return
    if isinstance(cuda, torch.Tensor):  # one device's state (the old world-model layout)
        if device is not None and torch.device(device).type == "cuda":
            torch.cuda.set_rng_state(cuda, torch.device(device))
    elif len(cuda):
        torch.cuda.set_rng_state_all(cuda)
