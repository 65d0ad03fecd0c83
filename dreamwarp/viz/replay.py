# SPDX-License-Identifier: MIT
"""Kinematic replay of HOI clips into a Rerun recording.

Entities per clip (``<clip>`` is the clip name)::

    /clips/<clip>/humanoid/<body>   52 bodies as their geoms, posed from the clip's body_pos/body_quat,
                                    coloured by the clip's contact labels
    /clips/<clip>/object            the object mesh (or proxy, or axes when unavailable), coloured by
                                    the object contact flag
    /clips/<clip>/fk/<body>         optional ghost: FK of the fitted humanoid from the converted joint
                                    coordinates (what the simulator will be driven with)
    /plots/<clip>/contacts          bodies touching (label 1) and the object contact flag per frame
    /plots/<clip>/fk_error_cm       optional: mean key-body distance FK vs data (cm)
    /log                            one line per clip: name, object, frames

Layouts: "sequence" (default) plays the clips one after another on the ``frame``/``time``
timelines (a ``clip_frame`` timeline gives the frame inside the clip; each clip is cleared when
it ends, unless it is the last), "grid" starts every clip at frame 0, side by side,
``grid_spacing`` m apart. :func:`replay_blueprint` lays out a 3D view, the plots and the log and
plays the ``frame`` timeline at the clip rate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from dreamwarp.assets.fitting import SubjectSkeletons, key_body_error
from dreamwarp.assets.kinematics import (
    forward_kinematics,
    joint_coords_from_body_quat,
    local_quat_from_hinges,
)
from dreamwarp.assets.objects import ObjectAsset
from dreamwarp.data.clip import CLIP_ROBOT, ClipError, HoiClip
from dreamwarp.viz.rerun_log import (
    DEFAULT_STYLE,
    RerunStyle,
    log_ghost,
    log_humanoid_poses,
    log_humanoid_shapes,
    log_object_poses,
    log_object_shape,
    log_scalars,
    set_time,
)

LAYOUTS = ("sequence", "grid")


@dataclass(frozen=True)
class ReplayConfig:
    """How clips are laid out and what is drawn; see the module docstring."""

    layout: str = "sequence"
    grid_spacing: float = 3.0  # m between clips in the grid layout
    fk: bool = False  # overlay the fitted humanoid's FK from converted joint coordinates
    plots: bool = True
    root: str = "/clips"
    plots_root: str = "/plots"
    style: RerunStyle = DEFAULT_STYLE

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")


@dataclass
class ClipSpan:
    """Where one clip went: entity path and its frames [start, start + num_frames) on ``frame``."""

    name: str
    path: str
    start: int
    num_frames: int


@dataclass
class ReplaySummary:
    clips: list[ClipSpan] = field(default_factory=list)

    @property
    def total_frames(self) -> int:
        """Frames on the ``frame`` timeline (the longest clip in the grid layout)."""
        return max((c.start + c.num_frames for c in self.clips), default=0)

    @property
    def clip_frames(self) -> int:
        """Sum of the clips' frame counts."""
        return sum(c.num_frames for c in self.clips)


def select_clips(clips: Sequence[HoiClip], names: Sequence[str] | None = None, max_clips: int | None = None) -> list[HoiClip]:
    """The clips called ``names`` (in that order; all if None), at most ``max_clips``."""
    if names:
        by_name = {c.name: c for c in clips}
        missing = [n for n in names if n not in by_name]
        if missing:
            shown = ", ".join(sorted(by_name)[:20]) + (" ..." if len(by_name) > 20 else "")
            raise ClipError(f"no clip named {', '.join(missing)}; available: {shown}")
        clips = [by_name[n] for n in names]
    if max_clips is not None:
        if max_clips < 1:
            raise ValueError(f"max_clips must be >= 1, got {max_clips}")
        clips = list(clips)[:max_clips]
    if not clips:
        raise ClipError("no clips to replay")
    return list(clips)


def replay_blueprint(fps: float = 30.0) -> rrb.Blueprint:
    """3D view of the clips, their plots and log beside it, ``frame`` timeline at ``fps``."""
    side = rrb.Vertical(rrb.TimeSeriesView(origin="/plots", name="plots"), rrb.TextLogView(origin="/log", name="clips"),
                        row_shares=[3, 1])
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="/", contents="/clips/**", name="replay"), side,
                                        column_shares=[3, 1]),
                         rrb.TimePanel(timeline="frame", fps=fps), collapse_panels=False)


def fk_poses(clip: HoiClip, offsets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """FK of the humanoid with bone ``offsets`` [52, 3], driven by the clip's root pose and the
    hinge coordinates converted from its body rotations: body_pos [T, 52, 3], body_quat [T, 52, 4]."""
    local = local_quat_from_hinges(joint_coords_from_body_quat(clip.body_quat, CLIP_ROBOT.parents))
    return forward_kinematics(clip.root_pos, clip.root_quat, local, offsets.to(clip.root_pos), CLIP_ROBOT.parents)


def begin_clip(rec: rr.RecordingStream, path: str, k: int, start: int, num_frames: int, fps: float, *, sequence: bool,
               num_clips: int, grid_spacing: float) -> tuple[np.ndarray, int | None, np.ndarray | None]:
    """Place clip ``k`` of ``num_clips`` on the timeline (sequence: from frame ``start``) or in the grid (its cell's
    offset on ``path``) and set the time to its first frame; returns its timeline frames [T], the frame its static
    shapes are logged at (sequence: ``start``, so the clip's Clear removes them; grid: None) and its clip-local
    frames [T] (sequence of several clips, else None)."""
    local = np.arange(num_frames)
    at = start if sequence else None
    lf = local if sequence and num_clips > 1 else None
    if not sequence:
        cols = math.ceil(math.sqrt(num_clips))
        offset = (grid_spacing * (k % cols), grid_spacing * (k // cols), 0.0)
        rec.log(path, rr.Transform3D(translation=offset), static=True)
        set_time(rec, 0, fps)
    else:
        set_time(rec, start, fps)
        if lf is not None:
            rec.set_time("clip_frame", sequence=0)
    return local + start, at, lf


def end_clip(rec: rr.RecordingStream, path: str, k: int, start: int, num_frames: int, fps: float, *, sequence: bool,
             num_clips: int) -> int:
    """Clear a sequence clip's entities where the next clip starts (the last clip stays, so the timeline ends on a
    real frame); returns the next clip's start frame."""
    if not sequence:
        return start
    if k + 1 < num_clips:
        set_time(rec, start + num_frames, fps)
        if num_clips > 1:
            rec.set_time("clip_frame", sequence=num_frames)
        rec.log(path, rr.Clear(recursive=True))
    return start + num_frames


def replay_clips(
    rec: rr.RecordingStream,
    clips: Sequence[HoiClip],
    objects: Mapping[str, ObjectAsset | None],
    cfg: ReplayConfig = ReplayConfig(),
) -> ReplaySummary:
    """Log ``clips`` into ``rec``; ``objects`` maps object names to assets (None: draw axes)."""
    if cfg.layout == "sequence" and len({c.fps for c in clips}) > 1:
        raise ClipError(f"clips have different frame rates {sorted({c.fps for c in clips})}; "
                        "one timeline needs one rate: replay them separately or use the grid layout")
    skeletons = SubjectSkeletons.fit(clips) if cfg.fk else None
    summary = ReplaySummary()
    start = 0
    sequence = cfg.layout == "sequence"
    for k, clip in enumerate(clips):
        if clip.object_name not in objects:
            raise KeyError(f"clip {clip.name}: no entry for object {clip.object_name!r} in objects")
        c = clip.to("cpu")
        part = rr.escape_entity_path_part(c.name)
        path, plots = f"{cfg.root}/{part}", f"{cfg.plots_root}/{part}"
        t = c.num_frames
        frames, at, lf = begin_clip(rec, path, k, start, t, c.fps, sequence=sequence, num_clips=len(clips),
                                    grid_spacing=cfg.grid_spacing)
        if sequence:
            rec.log("/log", rr.TextLog(f"{c.name}: {t} frames, object {c.object_name}, frames {start}-{start + t - 1}"))

        hum = f"{path}/humanoid"
        log_humanoid_shapes(rec, hum, frame=at, fps=c.fps)
        log_humanoid_poses(rec, hum, c.body_pos, c.body_quat, frames, c.fps, contact=c.contact, local_frames=lf, style=cfg.style)
        asset = objects[c.object_name]
        log_object_shape(rec, f"{path}/object", None if asset is None else asset.mesh, frame=at, fps=c.fps, style=cfg.style)
        log_object_poses(rec, f"{path}/object", c.obj_pos, c.obj_quat, frames, c.fps,
                         obj_contact=None if asset is None else c.obj_contact, local_frames=lf, style=cfg.style)
        if cfg.plots:
            touching = (c.contact > 0.5).sum(-1).float()
            log_scalars(rec, f"{plots}/contacts", torch.stack([touching, c.obj_contact], -1), frames, c.fps,
                        names=["bodies touching", "object contact"], local_frames=lf)
        if skeletons is not None:
            fk_pos, fk_quat = fk_poses(c, skeletons.for_subject(c.subject))
            log_ghost(rec, f"{path}/fk", fk_pos, fk_quat, frames, c.fps, shapes_at=at, local_frames=lf, style=cfg.style)
            if cfg.plots:
                err = key_body_error(fk_pos, c.body_pos) * 100.0
                log_scalars(rec, f"{plots}/fk_error_cm", err, frames, c.fps, names=["key-body FK error (cm)"], local_frames=lf)
        summary.clips.append(ClipSpan(c.name, path, start, t))
        start = end_clip(rec, path, k, start, t, c.fps, sequence=sequence, num_clips=len(clips))
    return summary
