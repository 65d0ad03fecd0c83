# SPDX-License-Identifier: MIT
"""Which reference a student tracks and is scored against (docs/student.md#reference): ``mocap`` (the run's
``data``, the MoCap clips the teachers were trained on) or ``retarget`` (the teacher-corrected clips of
``dreamwarp retarget``: the teachers' own simulated states on the clips they complete), as InterMimic's and
DreamMimic's students train on the teachers' retarget. The tracked clips are also E_r's and E_o's reference at
evaluation.

A run with ``reference="retarget"`` reads its clips from ``reference_data`` (a retargeted clip folder); when none is
given, :func:`ensure_reference` makes one from the run's teachers into ``RUN/reference/`` (written under a temporary
name and renamed, so a folder of that name is always complete) and records its absolute path in config.json.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dreamwarp.data.clip import HoiClip
from dreamwarp.errors import UserError

log = logging.getLogger(__name__)

REFERENCES = ("mocap", "retarget")
REFERENCE_DIR = "reference"  # RUN/reference/: the retarget a run made of its teachers
REPORT_NAME = "retarget.json"  # what dreamwarp retarget writes beside its clips (dreamwarp.learn.runners.retarget)
# what --reference-data holds: our own retarget (a dreamwarp retarget folder) or InterMimic's published set
REFERENCE_KINDS = {"dreamwarp": "a dreamwarp retarget folder (retarget.json beside the clips)",
                   "intermimic": "InterMimic's teacher-corrected set (OMOMO_retarget layout: frame 0 blank, dropped)"}


def reference_kind(path: str | Path) -> str:
    """Which retargeted clips ``path`` holds (a key of :data:`REFERENCE_KINDS`): a folder with ``retarget.json`` is our
    own ``dreamwarp retarget`` output; files in InterMimic's OMOMO_retarget layout (blank frame 0,
    :func:`dreamwarp.data.clip_repair.blank_first_frame`, read from the first file) are InterMimic's. UserError naming
    the path for anything else (e.g. MoCap clips given as the reference)."""
    import torch

    from dreamwarp.data.clip_repair import blank_first_frame

    p = Path(path)
    if (p / REPORT_NAME).is_file() or (p.is_file() and (p.parent / REPORT_NAME).is_file()):
        return "dreamwarp"
    files = sorted(p.rglob("*.pt")) if p.is_dir() else [p] if p.is_file() else []
    if not files:
        raise UserError(f"--reference-data {p}: no such file or folder of .pt clips")
    try:
        raw = torch.load(str(files[0]), map_location="cpu", weights_only=True)
    except Exception as e:  # unreadable: the clip loader names the problem
        raise UserError(f"--reference-data {files[0]}: unreadable clip file ({type(e).__name__})") from e
    if isinstance(raw, torch.Tensor) and raw.is_floating_point() and blank_first_frame(raw.detach()):
        return "intermimic"
    raise UserError(f"--reference-data {p}: neither {REFERENCE_KINDS['dreamwarp']} nor {REFERENCE_KINDS['intermimic']}; "
                    "MoCap clips are --data (with --reference mocap)")


def check_reference(reference: str, reference_data: str | None) -> None:
    """ValueError for an unknown reference, or a retarget folder given with the MoCap reference."""
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
    if reference == "mocap" and reference_data is not None:
        raise ValueError(f"reference_data {reference_data!r} is a retargeted clip folder: it needs reference 'retarget' "
                         "(--reference retarget)")


def make_reference(teachers: Sequence[str], out: str | Path, *, data: str | None, assets: str | None,
                   object_name: str | None, device: str) -> Path:
    """Retarget every teacher checkpoint on its clips of ``data`` (None: each teacher's own data; ``object_name``
    only with one teacher) and write all kept clips with one ``retarget.json`` into the folder ``out``."""
    from dreamwarp.learn.runners.retarget import (
        RetargetResult,
        retarget_checkpoint,
        write_retarget,
    )

    if not teachers:
        raise UserError("a retargeted reference needs at least one teacher checkpoint")
    obj = object_name if len(teachers) == 1 else None
    results = [retarget_checkpoint(t, data=data, assets=assets, object_name=obj, device=device) for t in teachers]
    clips = [c for r in results for c in r.clips]
    names = [c.name for c in clips]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise UserError(f"the teachers {list(teachers)} retarget clips of the same name ({', '.join(dup[:5])}): give "
                        "each its own clips, or retarget them yourself (dreamwarp retarget) into separate folders")
    if not clips:
        raise UserError(f"the teachers {list(teachers)} complete none of their clips: there is no retargeted reference "
                        "to train on (train them longer, or use --reference mocap)")
    meta: dict[str, Any] = results[0].meta if len(results) == 1 else {"teachers": [r.meta for r in results]}
    combined = RetargetResult(clips, [rec for r in results for rec in r.records], meta)
    out = Path(out)
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():  # an interrupted earlier attempt
        shutil.rmtree(tmp)
    write_retarget(combined, tmp)
    tmp.rename(out)
    return out


def ensure_reference(cfg: Any, run_dir: str | Path, *, make: bool = True) -> Any:
    """``cfg`` (a StudentRunConfig) with ``reference_data`` set when its reference is ``retarget``: the given folder,
    else ``run_dir/reference/`` (made from the run's teachers on its data when absent and ``make``)."""
    check_reference(cfg.reference, cfg.reference_data)
    if cfg.reference == "retarget" and cfg.reference_data is not None:
        kind = reference_kind(cfg.reference_data)
        if make:  # once per run (train_student checks again with make=False)
            log.info("reference %s: %s", cfg.reference_data, REFERENCE_KINDS[kind])
    if cfg.reference != "retarget" or cfg.reference_data is not None:
        return cfg
    target = (Path(run_dir) / REFERENCE_DIR).absolute()
    if not target.is_dir():
        if not make:
            raise UserError(f"{target}: missing (the run's retargeted reference)")
        make_reference(cfg.teachers, target, data=cfg.data, assets=cfg.assets, object_name=cfg.object_name,
                       device=cfg.device)
    return dataclasses.replace(cfg, reference_data=str(target))


def mocap_clips(cfg: Any, teacher: Any = None) -> list[HoiClip] | None:
    """The MoCap clips a StudentRunConfig's teacher group reads (None with the MoCap reference: the tracked clips
    are those): ``data``'s whole clips of the teacher's object and subjects, which the env aligns with the retargeted
    clips by name and frame (:func:`dreamwarp.data.dataset.aligned_clips`). InterMimic's student does the same: its
    teachers observe OMOMO, its own observation, reward and termination use OMOMO_retarget (docs/reference.md)."""
    if cfg.reference != "retarget":
        return None
    from dreamwarp.learn.runners.teacher import select_clips

    task = cfg.task_config(teacher)
    return select_clips(dataclasses.replace(task, data=cfg.data, segments="whole"))


def clip_source(cfg: Any) -> str | None:
    """The clip file or folder a StudentRunConfig's envs track: ``data`` (mocap) or ``reference_data`` (retarget)."""
    if cfg.reference != "retarget":
        return cfg.data
    if cfg.reference_data is None:
        raise UserError("reference 'retarget' without reference_data: train_student and eval make the run's "
                        "reference/ folder first (dreamwarp.learn.runners.reference.ensure_reference)")
    return cfg.reference_data
