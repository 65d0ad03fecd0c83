# SPDX-License-Identifier: MIT
"""Which checkpoint a command was given: a policy run's ``model_<it>.pt`` (or its run folder), checked
before anything is built, with one clear error for a world-model run, a folder without checkpoints or
a malformed ``config.json``."""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path
from typing import Any

from dreamwarp.errors import UserError, one_line
from dreamwarp.learn.runners.checkpoint import latest_checkpoint

CONFIG_NAME = "config.json"
_CHECKPOINT_NAME = re.compile(r"^model_\d+\.pt$")


def read_run_config(path: Path) -> dict[str, Any]:
    """A run's ``config.json`` as a dict; a clear error naming the file when it is missing or malformed."""
    if not path.is_file():
        raise UserError(f"{path}: missing (a run folder holds the config.json its checkpoints were trained with)")
    try:
        cfg = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: malformed JSON ({e})") from e
    if not isinstance(cfg, dict):
        raise UserError(f"{path}: expected a JSON object of run settings, found {type(cfg).__name__}")
    return cfg


def run_kind(cfg: dict[str, Any]) -> str:
    """"policy" (teacher / generalist runs: PPO settings), "student" (train-student runs: teacher checkpoints and
    the student algorithm's settings), "dreamer" (train-dreamer runs: the imagination actor-critic's settings) or
    "world-model" (train-wm runs)."""
    if isinstance(cfg.get("algorithm"), dict) and "imagination" in cfg["algorithm"]:
        return "dreamer"
    if "teachers" in cfg and "algorithm" in cfg:
        return "student"
    if "ppo" in cfg:
        return "policy"
    if "rssm" in cfg or "encoder" in cfg:
        return "world-model"
    return "unknown"


def resolve_policy_checkpoint(path: str | Path, what: str = "checkpoint", kinds: tuple[str, ...] = ("policy",)) -> Path:
    """``model_<it>.pt`` of a policy run, or the newest one of a run folder; the run's config.json must read and
    its kind be one of ``kinds`` ("policy": teacher / generalist; "student": train-student)."""
    from dreamwarp.learn.runners.teacher_export import is_exported_teacher, read_exported_teacher

    p = Path(path)
    if not p.exists():
        raise UserError(f"{what} {p}: no such file or folder")
    if p.is_file() and is_exported_teacher(p):  # ``dreamwarp export``: a teacher policy with its own config
        if "policy" not in kinds:
            raise UserError(f"{what} {p}: is an exported teacher; this command takes a {' or '.join(kinds)} checkpoint")
        return p
    run = p if p.is_dir() else p.parent
    cfg_file = run / CONFIG_NAME
    kind = run_kind(read_run_config(cfg_file)) if cfg_file.is_file() else None
    if kind == "world-model":
        raise UserError(f"{what} {p}: is a world-model run (train-wm); this command takes a policy checkpoint "
                        "model_<iteration>.pt of train-teacher / train-generalist (or its run folder)")
    if p.is_dir():
        found = latest_checkpoint(p)
        if found is None:
            raise UserError(f"{what} {p}: folder holds no model_<iteration>.pt checkpoint")
        p = found
    if kind is None:
        if _CHECKPOINT_NAME.match(p.name) and zipfile.is_zipfile(p):  # a training checkpoint taken out of its run
            raise UserError(f"{what} {p}: a training checkpoint needs its run's {CONFIG_NAME} beside it ({cfg_file} is "
                            "missing): pass it inside its run folder, or a teacher written by `dreamwarp export`")
        try:  # a zip file without config.json beside it: say why it is not an exported teacher either
            read_exported_teacher(p)
            reason = ""
        except (ValueError, OSError) as e:  # its damage (truncated, CRC), not torch's unpickling prose
            reason = f": {one_line(e)}" if zipfile.is_zipfile(p) and "not a teacher exported" not in str(e) else ""
        raise UserError(f"{what} {p}: neither a teacher exported by `dreamwarp export` nor a checkpoint with its run's "
                        f"{CONFIG_NAME} beside it{reason}")
    if kind in ("student", "dreamer") and kind not in kinds:
        raise UserError(f"{what} {p}: is a {kind} run (train-{kind}); this command takes a teacher checkpoint "
                        "model_<iteration>.pt of train-teacher / train-generalist (or its run folder)")
    if kind not in kinds:
        raise UserError(f"{what} {p}: {cfg_file} is not the config of a policy run (no PPO settings)")
    return p
