# SPDX-License-Identifier: MIT
"""Subject fitting: the data's skeleton is subject-specific (docs/task.md#humanoid).

Bone offsets are recovered from a clip's own body positions and rotations,
``offset_b = mean_t R(q_parent(t))^T (p_b(t) - p_parent(t))``, so that forward kinematics of the
fitted humanoid with the converted joint coordinates reproduces the clip's body positions.

A rigid bone has the same local offset in every frame (measured spread ~1e-7 m on OMOMO). Bones
whose local offset spreads by more than ``MAX_BONE_SPREAD`` are unreliable data (the index-finger
bodies of the original OMOMO release, docs/task.md#clip-format: spreads of 1-34 cm) and keep the generic
skeleton's offset; this is logged.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch

from dreamwarp.assets.kinematics import (
    forward_kinematics,
    joint_coords_from_body_quat,
    local_quat_from_hinges,
    local_quat_from_rotvec,
)
from dreamwarp.data.clip import CLIP_ROBOT, HoiClip
from dreamwarp.rotations import quat_apply_inverse

log = logging.getLogger(__name__)

MAX_BONE_SPREAD = 0.005  # m: std of a bone's local offset over frames above which the bone is unreliable


def fit_offsets(clips: Iterable[HoiClip], max_spread: float = MAX_BONE_SPREAD) -> torch.Tensor:
    """Bone offsets [52, 3] (row 0 zero) averaged over every frame of the given clips.

    Bones whose per-frame local offsets spread (std norm) by more than ``max_spread`` m keep the
    generic offset (see the module docstring).
    """
    s1 = s2 = None
    count = 0
    parents = torch.tensor(CLIP_ROBOT.parents[1:])
    names = []
    for c in clips:
        d = c.body_pos[:, 1:] - c.body_pos[:, parents.to(c.device)]  # [T, 51, 3]
        local = quat_apply_inverse(c.body_quat[:, parents.to(c.device)], d).double()
        a, b = local.sum(0), (local * local).sum(0)
        s1, s2 = (a, b) if s1 is None else (s1 + a.to(s1.device), s2 + b.to(s2.device))
        count += c.num_frames
        names.append(c.name)
    if s1 is None:
        raise ValueError("fit_offsets needs at least one clip")
    mean = s1 / count
    spread = (s2 / count - mean * mean).clamp_min(0).sum(-1).sqrt()  # [51]
    bad = spread > max_spread
    generic = CLIP_ROBOT.generic_offsets(torch.float64, mean.device)[1:]
    if bool(bad.any()):
        log.warning(
            "fit_offsets: %d bones vary across frames (unreliable body positions in the data) and keep the generic offset: %s",
            int(bad.sum()), ", ".join(f"{CLIP_ROBOT.body_names[i + 1]} ({100 * float(spread[i]):.1f} cm)" for i in bad.nonzero().flatten().tolist()),
        )
    out = torch.zeros(CLIP_ROBOT.num_bodies, 3, dtype=torch.float32, device=mean.device)
    out[1:] = torch.where(bad[:, None], generic, mean).float()
    return out


@dataclass
class SubjectSkeletons:
    """Fitted bone offsets per subject; unknown subjects fall back to the generic skeleton."""

    offsets: dict[str, torch.Tensor]

    @classmethod
    def fit(cls, clips: Sequence[HoiClip]) -> SubjectSkeletons:
        by_subject: dict[str, list[HoiClip]] = {}
        for c in clips:
            by_subject.setdefault(c.subject, []).append(c)
        return cls({s: fit_offsets(cs) for s, cs in sorted(by_subject.items())})

    def for_subject(self, subject: str) -> torch.Tensor:
        if subject in self.offsets:
            return self.offsets[subject]
        return CLIP_ROBOT.generic_offsets()


def key_body_error(body_pos: torch.Tensor, ref_pos: torch.Tensor) -> torch.Tensor:
    """Mean key-body (21 bodies, docs/task.md#humanoid) position error per frame, [T, 52, 3] x2 -> [T] (m)."""
    ids = torch.tensor(CLIP_ROBOT.key_body_ids, device=body_pos.device)
    return (body_pos[:, ids] - ref_pos[:, ids]).norm(dim=-1).mean(-1)


FK_VARIANTS = ("generic+rotvec", "fitted+rotvec", "fitted+joint_coords")


def fk_errors(clip: HoiClip, fitted_offsets: torch.Tensor) -> dict[str, float]:
    """Mean key-body FK error (cm) of the three variants of the ``fk-error`` command for one clip.

    * generic+rotvec: XML skeleton, the DoF columns fed straight into the x, y, z hinges;
    * fitted+rotvec: fitted skeleton, same hinge angles;
    * fitted+joint_coords: fitted skeleton, hinge angles converted from the body rotations.
    """
    generic = CLIP_ROBOT.generic_offsets(device=clip.device)
    fitted = fitted_offsets.to(clip.device)
    rotvec_as_hinges = local_quat_from_hinges(clip.dof_rotvec)
    converted = local_quat_from_hinges(joint_coords_from_body_quat(clip.body_quat, CLIP_ROBOT.parents))
    out = {}
    for name, offsets, local in (
        ("generic+rotvec", generic, rotvec_as_hinges),
        ("fitted+rotvec", fitted, rotvec_as_hinges),
        ("fitted+joint_coords", fitted, converted),
    ):
        pos, _ = forward_kinematics(clip.root_pos, clip.root_quat, local, offsets, CLIP_ROBOT.parents)
        out[name] = 100.0 * float(key_body_error(pos, clip.body_pos).mean())
    return out


def exact_rotvec_fk_error(clip: HoiClip, fitted_offsets: torch.Tensor) -> float:
    """Key-body error (cm) of FK with the DoF columns read as exact local rotations (a check)."""
    pos, _ = forward_kinematics(clip.root_pos, clip.root_quat, local_quat_from_rotvec(clip.dof_rotvec), fitted_offsets.to(clip.device),
                                CLIP_ROBOT.parents)
    return 100.0 * float(key_body_error(pos, clip.body_pos).mean())
