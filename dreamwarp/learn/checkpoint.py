# SPDX-License-Identifier: MIT
"""Atomic checkpoints, the resolved config beside them, and RNG capture for exact resumption.

A checkpoint is one ``torch.save`` dict written to ``<name>.tmp`` in the target folder, flushed,
fsynced and renamed over the target with ``os.replace`` (atomic on POSIX), so a crash leaves either
the old file or the new one, never half of one. ``config.json`` (the resolved run config) is
written the same way. :func:`rng_state` / :func:`set_rng_state` capture Python, NumPy and torch
(CPU + every CUDA device) generators so ``--resume`` continues with the same random stream.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_FORMAT = 1
_NAME = re.compile(r"^model_(\d+)\.pt$")


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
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


def load_checkpoint(path: str | Path, map_location: str | torch.device | None = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`, with a clear error for other files."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    state = torch.load(path, map_location=map_location, weights_only=False)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a dreamwarp checkpoint (format {CHECKPOINT_FORMAT})")
    return state


def config_to_dict(config: Any) -> Any:
    """Dataclasses (nested), dicts, lists and paths -> JSON-ready values."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return {f.name: config_to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, dict):
        return {str(k): config_to_dict(v) for k, v in config.items()}
    if isinstance(config, (list, tuple)):
        return [config_to_dict(v) for v in config]
    if isinstance(config, Path):
        return str(config)
    if config is None or isinstance(config, (bool, int, float, str)):
        return config
    raise TypeError(f"config value of type {type(config).__name__} cannot be written as JSON")


def save_config(folder: str | Path, config: Any, name: str = "config.json") -> Path:
    """Atomically write the resolved config as JSON in ``folder``."""
    path = Path(folder) / name
    text = json.dumps(config_to_dict(config), indent=2, sort_keys=True) + "\n"
    _atomic_write(path, lambda f: f.write(text.encode()))
    return path


def load_config(folder: str | Path, name: str = "config.json") -> dict[str, Any]:
    return json.loads((Path(folder) / name).read_text())


def checkpoint_path(folder: str | Path, iteration: int) -> Path:
    return Path(folder) / f"model_{iteration:06d}.pt"


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The ``model_<iteration>.pt`` with the highest iteration in ``folder`` (None if there is none)."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
    return max(found)[1] if found else None


def rng_state() -> dict[str, Any]:
    """Every global generator the training loop draws from."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
