# SPDX-License-Identifier: MIT
"""Kinematic replay of clips retargeted to a URDF robot (the G1) by IK, into a Rerun recording.

Each clip's motion comes from :func:`dreamwarp.assets.motion_ik_cache.retargeted_motions` (cached on disk); every
robot body is posed by :class:`~dreamwarp.assets.motion_ik.TreeFK` of its root pose and joint angles. Entities per
clip (``<clip>`` is the clip name)::

    /clips/<clip>/robot/<body>      every robot body as its Newton collision shape (:mod:`dreamwarp.viz.newton_shapes`),
                                    posed by FK, coloured by the contact label of the clip body it follows
                                    (``spec.clip_body_ids``)
    /clips/<clip>/object            the object, placed as the motion library's keypoint reference places it
                                    (``spec.reference_positions``: xy x ``reference_xy_scale``)
    /clips/<clip>/ik_targets        the IK's key-body targets [K] per frame (points, ``target_color``)
    /clips/<clip>/ik_key_bodies     the solution's key bodies [K] per frame (points, ``key_color``)
    /clips/<clip>/source_key_bodies optional: the clip's SMPL-X bodies the key bodies follow, placed by
                                    ``spec.reference_positions`` (points, ``source_color``)
    /plots/<clip>/ik_error_cm       mean |key body - target| per frame (cm)
    /log                            one line per clip

Layouts as in :mod:`dreamwarp.viz.replay` ("sequence": one after another, each clip cleared when it ends but the
last; "grid": side by side). Everything per frame goes through ``send_columns``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr
import torch

from dreamwarp.assets.g1 import UrdfRobotSpec
from dreamwarp.assets.motion_ik import RetargetedMotion, TreeFK
from dreamwarp.assets.objects import ObjectAsset
from dreamwarp.data.clip import ClipError, HoiClip
from dreamwarp.rotations import matrix_to_quat
from dreamwarp.viz.replay import LAYOUTS, ClipSpan, ReplaySummary, begin_clip, end_clip
from dreamwarp.viz.rerun_log import (
    DEFAULT_STYLE,
    RerunStyle,
    Rgba,
    log_humanoid_poses,
    log_humanoid_shapes,
    log_object_poses,
    log_object_shape,
    log_scalars,
    set_time,
    time_columns,
)


@dataclass(frozen=True)
class RobotReplayConfig:
    """How retargeted clips are laid out and drawn; see the module docstring."""

    layout: str = "sequence"
    grid_spacing: float = 3.0  # m between clips in the grid layout
    source: bool = False  # also draw the clip's SMPL-X bodies the key bodies follow
    plots: bool = True
    root: str = "/clips"
    plots_root: str = "/plots"
    target_color: Rgba = (255, 150, 30, 255)  # IK targets: orange
    key_color: Rgba = (40, 110, 255, 255)  # the solution's key bodies: blue
    source_color: Rgba = (200, 60, 200, 255)  # source SMPL-X key bodies: magenta
    point_radius: float = 0.015  # m
    style: RerunStyle = DEFAULT_STYLE

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")


def robot_body_poses(fk: TreeFK, motion: RetargetedMotion) -> tuple[torch.Tensor, torch.Tensor]:
    """Every robot body's world pose from the motion by FK: positions [T, B, 3], xyzw quaternions [T, B, 4]."""
    with torch.no_grad():
        pos, rot = fk(motion.root_pos.float().cpu(), motion.root_quat.float().cpu(), motion.joint_q.float().cpu())
    return pos, matrix_to_quat(rot)


def robot_contact_labels(spec: UrdfRobotSpec, clip: HoiClip) -> torch.Tensor | None:
    """Contact labels [T, B] of the robot's bodies: those of the clip body each follows (None without a mapping)."""
    if spec.clip_body_ids is None:
        return None
    return clip.contact[:, list(spec.clip_body_ids)]


def _log_points(rec: rr.RecordingStream, path: str, points: torch.Tensor, frames: np.ndarray, fps: float,
                color: Rgba, radius: float, *, at: int | None, local_frames: np.ndarray | None) -> None:
    """points [T, K, 3] at ``frames`` [T] (one send_columns); colour and radius once (static, or at frame ``at``)."""
    p = points.detach().cpu().numpy().astype(np.float32)
    t, k = p.shape[:2]
    if at is not None:
        set_time(rec, at, fps)
    rec.log(path, rr.Points3D.from_fields(colors=[color], radii=[radius]), static=at is None)
    rec.send_columns(path, time_columns(frames, fps, local_frames),
                     rr.Points3D.columns(positions=p.reshape(t * k, 3)).partition([k] * t))


def replay_robot_clips(
    rec: rr.RecordingStream,
    spec: UrdfRobotSpec,
    clips: Sequence[HoiClip],
    motions: Sequence[RetargetedMotion],
    objects: Mapping[str, ObjectAsset | None],
    cfg: RobotReplayConfig = RobotReplayConfig(),
) -> ReplaySummary:
    """Log ``clips`` retargeted to ``spec`` (``motions[i]`` the retargeting of ``clips[i]``) into ``rec``;
    ``objects`` maps object names to assets (None: draw axes)."""
    if len(motions) != len(clips):
        raise ValueError(f"{len(motions)} retargeted motions for {len(clips)} clips")
    if cfg.layout == "sequence" and len({c.fps for c in clips}) > 1:
        raise ClipError(f"clips have different frame rates {sorted({c.fps for c in clips})}; "
                        "one timeline needs one rate: replay them separately or use the grid layout")
    fk = TreeFK(spec)
    key_clip_bodies = None if spec.clip_body_ids is None else [spec.clip_body_ids[b] for b in spec.key_body_ids]
    summary = ReplaySummary()
    start = 0
    sequence = cfg.layout == "sequence"
    for k, (clip, m) in enumerate(zip(clips, motions, strict=True)):
        if clip.object_name not in objects:
            raise KeyError(f"clip {clip.name}: no entry for object {clip.object_name!r} in objects")
        c = clip.to("cpu")
        t = c.num_frames
        if m.root_pos.shape[0] != t:
            raise ValueError(f"clip {c.name}: {t} frames but its retargeted motion {m.name} has {m.root_pos.shape[0]}")
        part = rr.escape_entity_path_part(c.name)
        path, plots = f"{cfg.root}/{part}", f"{cfg.plots_root}/{part}"
        frames, at, lf = begin_clip(rec, path, k, start, t, c.fps, sequence=sequence, num_clips=len(clips),
                                    grid_spacing=cfg.grid_spacing)
        fit = m.info.get("fit_cm") if isinstance(m.info, dict) else None
        rec.log("/log", rr.TextLog(f"{c.name} on {spec.name}: {t} frames, object {c.object_name}"
                                   + (f", frames {start}-{start + t - 1}" if sequence else "")
                                   + (f", IK fit {fit:.2f} cm" if fit is not None else "")))

        body_pos, body_quat = robot_body_poses(fk, m)
        robot = f"{path}/robot"
        log_humanoid_shapes(rec, robot, frame=at, fps=c.fps, robot=spec)
        log_humanoid_poses(rec, robot, body_pos, body_quat, frames, c.fps, contact=robot_contact_labels(spec, c),
                           local_frames=lf, style=cfg.style, robot=spec)
        _, ref_bodies, obj_pos = spec.reference_positions(c.root_pos, c.body_pos, c.obj_pos)
        asset = objects[c.object_name]
        log_object_shape(rec, f"{path}/object", None if asset is None else asset.mesh, frame=at, fps=c.fps, style=cfg.style)
        log_object_poses(rec, f"{path}/object", obj_pos, c.obj_quat, frames, c.fps,
                         obj_contact=None if asset is None else c.obj_contact, local_frames=lf, style=cfg.style)
        _log_points(rec, f"{path}/ik_targets", m.targets, frames, c.fps, cfg.target_color, cfg.point_radius, at=at,
                    local_frames=lf)
        _log_points(rec, f"{path}/ik_key_bodies", m.key_pos, frames, c.fps, cfg.key_color, cfg.point_radius, at=at,
                    local_frames=lf)
        if cfg.source and key_clip_bodies is not None:
            _log_points(rec, f"{path}/source_key_bodies", ref_bodies[:, key_clip_bodies], frames, c.fps,
                        cfg.source_color, cfg.point_radius, at=at, local_frames=lf)
        if cfg.plots:
            err = (m.key_pos.cpu() - m.targets.cpu()).norm(dim=-1).mean(-1) * 100.0
            log_scalars(rec, f"{plots}/ik_error_cm", err, frames, c.fps, names=["mean key body - IK target (cm)"],
                        local_frames=lf)
        summary.clips.append(ClipSpan(c.name, path, start, t))
        start = end_clip(rec, path, k, start, t, c.fps, sequence=sequence, num_clips=len(clips))
    return summary
