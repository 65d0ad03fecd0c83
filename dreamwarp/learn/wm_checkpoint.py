# SPDX-License-Identifier: MIT
"""World-model run directories: resolved ``config.json`` + atomically written ``checkpoint.pt``.

A checkpoint holds the trainer state (model incl. target normalisers, optimiser, counters), the step count and
the RNG states needed to continue a run exactly (torch CPU / CUDA, the replay's sampling generator).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from dreamwarp.models.wm_config import WorldModelConfig
from dreamwarp.models.world_model import WorldModel

CONFIG_NAME = "config.json"
CHECKPOINT_NAME = "checkpoint.pt"


def atomic_torch_save(obj: Any, path: str | Path) -> None:
    """torch.save to a temp file beside ``path``, then os.replace (never a half-written checkpoint)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def write_config(cfg: WorldModelConfig, run_dir: str | Path) -> Path:
    path = Path(run_dir) / CONFIG_NAME
    tmp = path.with_name(path.name + ".tmp")
    cfg.to_json(tmp)
    os.replace(tmp, path)
    return path


def rng_state(device: torch.device) -> dict[str, Any]:
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: dict[str, Any], device: torch.device) -> None:
    torch.set_rng_state(state["torch"])
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)


def resolve_run_dir(path: str | Path) -> Path:
    """A run directory, or a checkpoint file inside one -> the run directory (with a clear error if neither)."""
    p = Path(path)
    if p.is_file():
        p = p.parent
    if not (p / CONFIG_NAME).is_file() or not (p / CHECKPOINT_NAME).is_file():
        raise FileNotFoundError(f"{path}: not a world-model run directory (needs {CONFIG_NAME} and {CHECKPOINT_NAME})")
    return p


def load_world_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[WorldModel, dict[str, Any]]:
    """The trained model of a run directory (or its checkpoint file) on ``device``, and the checkpoint dict."""
    run = resolve_run_dir(path)
    cfg = WorldModelConfig.from_json(run / CONFIG_NAME)
    ckpt = torch.load(run / CHECKPOINT_NAME, map_location="cpu", weights_only=True)
    model = WorldModel(cfg)
    model.load_state_dict(ckpt["trainer"]["model"])
    return model.to(device), ckpt
