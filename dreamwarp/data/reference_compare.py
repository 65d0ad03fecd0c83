# SPDX-License-Identifier: MIT
"""Two retargeted references of the same clips side by side (docs/reference.md#ours-against-intermimics): per clip,
over the frames both hold (aligned by clip name and ``HoiClip.source_frame``), the mean distance of the 21 key bodies
(the clip format's key bodies of the robot's spec, ``RobotSpec.key_body_ids``: the bodies E_r averages), of the object's origin and the angle between
the object rotations; with the MoCap clips as well, how far each reference moved the key bodies from the MoCap.

``dreamwarp retarget TEACHER --out DIR --compare OTHER`` compares the clips it wrote with OTHER's (e.g. InterMimic's
OMOMO_retarget set); :func:`compare_clips` does it for any two clip lists.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import torch

from dreamwarp.data.clip import HoiClip
from dreamwarp.rotations import quat_angle, quat_conjugate, quat_mul


@dataclass
class ClipComparison:
    """One clip of both references; distances in cm (means over the common frames), angles in degrees."""

    name: str
    frames: int  # frames both references hold
    first_frame: int  # the source-clip frame of the first of them
    key_body_cm: float  # mean over frames of the mean key-body distance (ours vs theirs)
    key_body_max_cm: float  # the largest per-frame mean key-body distance
    object_cm: float  # mean object-origin distance
    object_deg: float  # mean angle between the object rotations
    ours_vs_mocap_cm: float | None = None  # mean key-body distance of ours from the MoCap (None: no MoCap given)
    theirs_vs_mocap_cm: float | None = None


@dataclass
class Comparison:
    rows: list[ClipComparison]
    only_ours: list[str]  # clip names one side lacks, or that share no frame with the other's
    only_theirs: list[str]  # (theirs: of the objects ours holds)

    def to_json(self) -> dict[str, Any]:
        return {"clips": [asdict(r) for r in self.rows], "only_ours": self.only_ours, "only_theirs": self.only_theirs,
                "mean": self.mean()}

    def mean(self) -> dict[str, float | None]:
        """Frame-weighted means of every distance over the compared clips (None where no clip has it)."""
        out: dict[str, float | None] = {}
        for key in ("key_body_cm", "object_cm", "object_deg", "ours_vs_mocap_cm", "theirs_vs_mocap_cm"):
            have = [(getattr(r, key), r.frames) for r in self.rows if getattr(r, key) is not None]
            n = sum(f for _, f in have)
            out[key] = round(sum(v * f for v, f in have) / n, 3) if n else None
        return out


def _key_body_cm(a: torch.Tensor, b: torch.Tensor, ids: list[int]) -> torch.Tensor:
    """Per-frame mean distance of the bodies ``ids`` in cm: [T, 52, 3] x2 -> [T]."""
    return (a[:, ids] - b[:, ids]).norm(dim=-1).mean(dim=-1) * 100.0


def _window(c: HoiClip, start: int, stop: int) -> slice:
    """Frames of ``c`` holding source frames [start, stop)."""
    return slice(start - c.source_frame, stop - c.source_frame)


def compare_clips(ours: Sequence[HoiClip], theirs: Sequence[HoiClip], mocap: Sequence[HoiClip] | None = None, *,
                  key_body_ids: Sequence[int]) -> Comparison:
    """Per-clip distances between two references of the same clips (see the module docstring), in ``ours``' order;
    ``key_body_ids``: the clip bodies the key-body distance averages (the robot spec's ``key_body_ids``)."""
    ids = list(key_body_ids)
    by_theirs = {c.name: c for c in theirs}
    by_mocap = {c.name: c for c in mocap or ()}
    rows, only_ours = [], []
    for a in ours:
        b = by_theirs.get(a.name)
        start = max(a.source_frame, b.source_frame) if b is not None else 0
        stop = min(a.source_frame + a.num_frames, b.source_frame + b.num_frames) if b is not None else 0
        if b is None or stop <= start:
            only_ours.append(a.name)
            continue
        sa, sb = _window(a, start, stop), _window(b, start, stop)
        kb = _key_body_cm(a.body_pos[sa].cpu(), b.body_pos[sb].cpu(), ids)
        obj_cm = (a.obj_pos[sa].cpu() - b.obj_pos[sb].cpu()).norm(dim=-1).mean() * 100.0
        angle = quat_angle(quat_mul(quat_conjugate(b.obj_quat[sb].cpu()), a.obj_quat[sa].cpu()))  # [T] rad
        row = ClipComparison(name=a.name, frames=stop - start, first_frame=start, key_body_cm=round(float(kb.mean()), 3),
                             key_body_max_cm=round(float(kb.max()), 3), object_cm=round(float(obj_cm), 3),
                             object_deg=round(math.degrees(float(angle.mean())), 3))
        m = by_mocap.get(a.name)
        if m is not None and m.source_frame <= start and stop <= m.source_frame + m.num_frames:
            sm = _window(m, start, stop)
            row.ours_vs_mocap_cm = round(float(_key_body_cm(a.body_pos[sa].cpu(), m.body_pos[sm].cpu(), ids).mean()), 3)
            row.theirs_vs_mocap_cm = round(float(_key_body_cm(b.body_pos[sb].cpu(), m.body_pos[sm].cpu(), ids).mean()), 3)
        rows.append(row)
    compared, objects = {r.name for r in rows}, {c.object_name for c in ours}
    only_theirs = sorted(n for n, c in by_theirs.items() if n not in compared and c.object_name in objects)
    return Comparison(rows, only_ours, only_theirs)


def format_comparison(cmp: Comparison, ours: str = "ours", theirs: str = "theirs") -> str:
    """A Markdown table, one line per compared clip and a frame-weighted mean line."""
    def f(x: float | None, digits: int = 1) -> str:
        return "–" if x is None else f"{x:.{digits}f}"

    lines = [f"| clip | frames | key bodies {ours}-{theirs} (cm) | max (cm) | object (cm) | object (deg) | "
             f"{ours}-MoCap (cm) | {theirs}-MoCap (cm) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in cmp.rows:
        lines.append(f"| {r.name} | {r.frames} | {f(r.key_body_cm)} | {f(r.key_body_max_cm)} | {f(r.object_cm)} | "
                     f"{f(r.object_deg)} | {f(r.ours_vs_mocap_cm)} | {f(r.theirs_vs_mocap_cm)} |")
    m = cmp.mean()
    lines.append(f"| **mean** | {sum(r.frames for r in cmp.rows)} | {f(m['key_body_cm'])} | – | {f(m['object_cm'])} | "
                 f"{f(m['object_deg'])} | {f(m['ours_vs_mocap_cm'])} | {f(m['theirs_vs_mocap_cm'])} |")
    if cmp.only_ours or cmp.only_theirs:
        lines += ["", f"not compared: {len(cmp.only_ours)} clip(s) only in {ours}, {len(cmp.only_theirs)} only in {theirs}"]
    return "\n".join(lines) + "\n"
