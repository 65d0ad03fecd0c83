# SPDX-License-Identifier: MIT
"""All clips on one device, padded and stacked, with batched reference lookup.

``MotionLibrary.reference(clip_ids [N], frames [N], offsets=(1, 16))`` returns a
:class:`Reference` whose tensors are shaped [N, K, ...] for K offsets, frames clamped to each
clip's last frame. Velocities are finite differences at the clip rate (docs/task.md#motion-library):
``v[t] = (x[t] - x[t-1]) * fps`` with ``v[0] = 0`` (or ``v[0] = v[1]``, the reference code's
``initVel``); angular velocities use the relative rotation ``log(q[t] q[t-1]^-1) * fps`` in the
world frame (the reference differences per-body exp-maps, which is wrong across large rotations).
Joint coordinates are the humanoid's own hinge angles converted from the body rotations
(:func:`dreamwarp.assets.kinematics.joint_coords_from_body_quat`), not the clip's rotation vectors.

The clips hold the SMPL-X bodies (:data:`dreamwarp.data.clip.CLIP_ROBOT`). A library for another robot
(``robot``) follows the clip bodies its :attr:`RobotSpec.clip_body_ids` names: their positions, rotations
and contact labels, the hinge angles of its own tree and the fitted offsets of those bones. The robot's
tree must be a subtree of the clip's (each body's parent follows the clip parent of the body it follows),
so that its forward kinematics reproduces those bodies exactly. A robot with ``keypoint_reference`` (the G1,
:mod:`dreamwarp.assets.g1`) follows any clip bodies' positions and rotations without that condition: its
``reference_positions`` places root, bodies and object (xy x 0.75 for the G1), its reference joint angles are its
``reference_joint_q`` (a fixed pose), and only its contact bodies keep the clip's contact labels. Such a robot with
``reference_mode="ik"`` (``g1-ik``) follows the clip retargeted to its joint angles instead
(:func:`dreamwarp.assets.motion_ik_cache.retargeted_motions`, all clips in one IK solve, cached on disk): root
pose and hinge angles from the motion, every body's pose from its forward kinematics (:class:`TreeFK`), the
object and contact labels as in the keypoint mode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import torch

from dreamwarp.assets.fitting import SubjectSkeletons
from dreamwarp.assets.kinematics import joint_coords_from_body_quat, wrap_angle
from dreamwarp.assets.objects import get_object
from dreamwarp.assets.robot import RobotSpec, default_robot
from dreamwarp.body_index import index_tensor
from dreamwarp.data.clip import CLIP_ROBOT, ClipError, HoiClip
from dreamwarp.rotations import matrix_to_quat, quat_conjugate, quat_mul, quat_to_rotvec

REFERENCE_MODES = ("keypoints", "ik")  # UrdfRobotSpec.reference_mode


@dataclass
class Reference:
    """Reference states at K frame offsets for N environments; all tensors [N, K, ...]."""

    root_pos: torch.Tensor  # [N, K, 3]
    root_quat: torch.Tensor  # [N, K, 4] xyzw
    root_lin_vel: torch.Tensor  # [N, K, 3]
    root_ang_vel: torch.Tensor  # [N, K, 3]
    joint_q: torch.Tensor  # [N, K, D] hinge coordinates (D = 153, B = 52 for SMPL-X)
    joint_qd: torch.Tensor  # [N, K, D]
    body_pos: torch.Tensor  # [N, K, B, 3]
    body_quat: torch.Tensor  # [N, K, B, 4]
    body_lin_vel: torch.Tensor  # [N, K, B, 3]
    body_ang_vel: torch.Tensor  # [N, K, B, 3]
    obj_pos: torch.Tensor  # [N, K, 3]
    obj_quat: torch.Tensor  # [N, K, 4]
    obj_lin_vel: torch.Tensor  # [N, K, 3]
    obj_ang_vel: torch.Tensor  # [N, K, 3]
    contact: torch.Tensor  # [N, K, B] labels in {-1, 0, 1}
    obj_contact: torch.Tensor  # [N, K]
    frame: torch.Tensor  # [N, K] long, the clamped frame index used

    def at(self, k: int) -> Reference:
        """The k-th offset only, keeping a K=1 axis."""
        return Reference(**{f.name: getattr(self, f.name)[:, k : k + 1] for f in fields(self)})


_FRAME_FIELDS = (
    "root_pos", "root_quat", "root_lin_vel", "root_ang_vel", "joint_q", "joint_qd", "body_pos", "body_quat",
    "body_lin_vel", "body_ang_vel", "obj_pos", "obj_quat", "obj_lin_vel", "obj_ang_vel", "contact", "obj_contact",
)


def linear_velocity(x: torch.Tensor, fps: float, first: str = "zero") -> torch.Tensor:
    """Backward finite difference along dim 0, [T, ...] -> [T, ...]."""
    v = torch.zeros_like(x)
    v[1:] = (x[1:] - x[:-1]) * fps
    if first == "next" and x.shape[0] > 1:
        v[0] = v[1]
    return v


def clip_bodies(robot: RobotSpec) -> tuple[int, ...]:
    """The clip body each body of ``robot`` follows (see the module docstring); ValueError naming the body when
    the robot's tree is not a subtree of the clip's."""
    sel = robot.clip_body_ids
    if getattr(robot, "keypoint_reference", False):  # follows clip positions and rotations only (the G1): any map
        if sel is None or any(not 0 <= c < CLIP_ROBOT.num_bodies for c in sel):
            raise ValueError(f"robot {robot.name!r}: clip_body_ids must name a clip body for every body")
        return tuple(sel)
    if sel is None:
        if robot.parents != CLIP_ROBOT.parents:
            raise ValueError(f"robot {robot.name!r} has another tree than the clips' {CLIP_ROBOT.name} bodies: give it "
                             "clip_body_ids (the clip body each of its bodies follows)")
        return tuple(range(robot.num_bodies))
    for b, c in enumerate(sel):
        if not 0 <= c < CLIP_ROBOT.num_bodies:
            raise ValueError(f"robot {robot.name!r}: body {robot.body_names[b]} follows clip body {c}, outside "
                             f"[0, {CLIP_ROBOT.num_bodies})")
        p = robot.parents[b]
        want = -1 if p < 0 else sel[p]
        if CLIP_ROBOT.parents[c] != want:
            raise ValueError(f"robot {robot.name!r}: body {robot.body_names[b]} follows clip body "
                             f"{CLIP_ROBOT.body_names[c]}, whose parent is not the clip body its own parent follows "
                             "(the robot's tree must be a subtree of the clip's)")
    return tuple(sel)


def angular_velocity(q: torch.Tensor, fps: float, first: str = "zero") -> torch.Tensor:
    """World-frame angular velocity from consecutive rotations, [T, ..., 4] -> [T, ..., 3]."""
    w = torch.zeros(q.shape[:-1] + (3,), dtype=q.dtype, device=q.device)
    w[1:] = quat_to_rotvec(quat_mul(q[1:], quat_conjugate(q[:-1]))) * fps
    if first == "next" and q.shape[0] > 1:
        w[0] = w[1]
    return w


class MotionLibrary:
    """Stacked clips [M, T_max, ...] on ``device``; see the module docstring.

    Attributes: ``names`` (M), ``lengths`` [M] long, ``clip_object`` [M] long index into
    ``object_names``, ``clip_subject`` [M] long index into ``subject_names``, ``object_points``
    [num_objects, 1024, 3] surface points in each object's frame, ``subject_offsets``
    [num_subjects, B, 3] fitted bone offsets of the robot's bodies, ``robot``.
    """

    def __init__(
        self,
        clips: Sequence[HoiClip],
        device: str | torch.device = "cpu",
        *,
        assets_dir: str | Path | None = None,
        first_frame_velocity: str = "zero",
        robot: RobotSpec | None = None,
    ) -> None:
        if not clips:
            raise ClipError("MotionLibrary needs at least one clip")
        if first_frame_velocity not in ("zero", "next"):
            raise ValueError(f"first_frame_velocity must be 'zero' or 'next', got {first_frame_velocity!r}")
        fps = {c.fps for c in clips}
        if len(fps) != 1:
            raise ClipError(f"clips have different frame rates {sorted(fps)}; resample them first")
        self.fps = float(fps.pop())
        self.robot = robot or default_robot()
        self._bodies = clip_bodies(self.robot)
        self.device = torch.device(device)
        self.names = [c.name for c in clips]
        self.object_names = sorted({c.object_name for c in clips})
        self.subject_names = sorted({c.subject for c in clips})
        self.lengths = torch.tensor([c.num_frames for c in clips], dtype=torch.long, device=self.device)
        self.clip_object = torch.tensor([self.object_names.index(c.object_name) for c in clips], device=self.device)
        self.clip_subject = torch.tensor([self.subject_names.index(c.subject) for c in clips], device=self.device)
        t_max = int(self.lengths.max())
        moved = [c.to(self.device) for c in clips]
        motions = self._retargeted(moved)
        per_clip = [self._frames(c, first_frame_velocity, m) for c, m in zip(moved, motions, strict=True)]
        self.data: dict[str, torch.Tensor] = {}
        for name in _FRAME_FIELDS:
            rows = []
            for d in per_clip:
                x = d[name]
                pad = x[-1:].expand((t_max - x.shape[0],) + x.shape[1:])  # repeat the last frame
                rows.append(torch.cat([x, pad], dim=0))
            self.data[name] = torch.stack(rows).contiguous()
        skeletons = SubjectSkeletons.fit(clips)
        sel = list(self._bodies)
        self.subject_offsets = torch.stack([skeletons.for_subject(s)[sel].to(self.device) for s in self.subject_names])
        self.object_points = torch.stack(
            [torch.as_tensor(get_object(n, assets_dir).points, dtype=torch.float32) for n in self.object_names]
        ).to(self.device)

    @property
    def num_clips(self) -> int:
        return len(self.names)

    def _retargeted(self, clips: list[HoiClip]) -> list:
        """The clips retargeted by IK (one solve, disk cache) for a robot with ``reference_mode="ik"``, else Nones."""
        mode = getattr(self.robot, "reference_mode", "keypoints")
        if mode not in REFERENCE_MODES:
            raise ValueError(f"robot {self.robot.name!r}: reference_mode {mode!r} is not one of {REFERENCE_MODES}")
        if mode == "keypoints":
            return [None] * len(clips)
        if not getattr(self.robot, "keypoint_reference", False) or not hasattr(self.robot, "urdf"):
            raise ValueError(f"robot {self.robot.name!r}: reference_mode 'ik' needs a URDF robot (UrdfRobotSpec)")
        from dreamwarp.assets.motion_ik import TreeFK
        from dreamwarp.assets.motion_ik_cache import retargeted_motions

        self._fk = TreeFK(self.robot, self.device)
        return retargeted_motions(self.robot, clips)

    def _frames(self, c: HoiClip, first: str, motion=None) -> dict[str, torch.Tensor]:
        """Reference tensors [T, ...] of one clip; ``motion``: its :class:`RetargetedMotion` (reference_mode "ik")."""
        sel = index_tensor(self._bodies, c.body_quat.device)
        body_pos, body_quat, contact = c.body_pos[:, sel], c.body_quat[:, sel], c.contact[:, sel]
        root_pos, root_quat, obj_pos = c.root_pos, c.root_quat, c.obj_pos
        if getattr(self.robot, "keypoint_reference", False):  # the robot's own reference placement and DoF pose
            root_pos, body_pos, obj_pos = self.robot.reference_positions(root_pos, body_pos, obj_pos)
            tracked = torch.zeros(self.robot.num_bodies, dtype=torch.bool, device=contact.device)
            tracked[list(self.robot.contact_body_ids)] = True
            contact = torch.where(tracked, contact, torch.zeros_like(contact))
            jq = self.robot.reference_joint_q(c.num_frames, body_quat.dtype, body_quat.device)
            if motion is not None:  # the retargeted motion: root, hinges and (by FK) every body; object as above
                root_pos, root_quat, jq = motion.root_pos, motion.root_quat, motion.joint_q
                pos, rot = self._fk(root_pos, root_quat, jq)
                body_pos, body_quat = pos, matrix_to_quat(rot)
        else:
            jq = joint_coords_from_body_quat(body_quat, self.robot.parents)
        jqd = torch.zeros_like(jq)
        jqd[1:] = wrap_angle(jq[1:] - jq[:-1]) * c.fps
        if first == "next":
            jqd[0] = jqd[1]
        return {
            "root_pos": root_pos,
            "root_quat": root_quat,
            "root_lin_vel": linear_velocity(root_pos, c.fps, first),
            "root_ang_vel": angular_velocity(root_quat, c.fps, first),
            "joint_q": jq,
            "joint_qd": jqd,
            "body_pos": body_pos,
            "body_quat": body_quat,
            "body_lin_vel": linear_velocity(body_pos, c.fps, first),
            "body_ang_vel": angular_velocity(body_quat, c.fps, first),
            "obj_pos": obj_pos,
            "obj_quat": c.obj_quat,
            "obj_lin_vel": linear_velocity(obj_pos, c.fps, first),
            "obj_ang_vel": angular_velocity(c.obj_quat, c.fps, first),
            "contact": contact,
            "obj_contact": c.obj_contact,
        }

    def reference(self, clip_ids: torch.Tensor, frames: torch.Tensor, offsets: Sequence[int] = (0,)) -> Reference:
        """Reference at ``frames + offset`` for each offset, clamped to [0, L-1]; tensors [N, K, ...]."""
        off = index_tensor(offsets, self.device)
        f = frames.to(self.device, torch.long)[:, None] + off[None, :]
        last = (self.lengths[clip_ids] - 1)[:, None]
        f = torch.minimum(f.clamp_min(0), last)
        c = clip_ids.to(self.device, torch.long)[:, None].expand_as(f)
        out = {name: self.data[name][c, f] for name in _FRAME_FIELDS}
        return Reference(**out, frame=f)

    def joint_q_at(self, clip_ids: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
        """The reference hinge angles [N, D] at ``frames`` (clamped to [0, L-1]) of each env's clip."""
        f = torch.minimum(frames.to(self.device, torch.long).clamp_min(0), self.lengths[clip_ids] - 1)
        return self.data["joint_q"][clip_ids.to(self.device, torch.long), f]

    def object_points_world(self, clip_ids: torch.Tensor, obj_pos: torch.Tensor, obj_quat: torch.Tensor) -> torch.Tensor:
        """Surface points of each env's object placed at a pose, [N, 3], [N, 4] -> [N, 1024, 3]."""
        from dreamwarp.rotations import quat_apply

        pts = self.object_points[self.clip_object[clip_ids]]  # [N, P, 3]
        return obj_pos[:, None, :] + quat_apply(obj_quat[:, None, :].expand(pts.shape[:-1] + (4,)), pts)
