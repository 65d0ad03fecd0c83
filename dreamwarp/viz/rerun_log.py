# SPDX-License-Identifier: MIT
"""Rerun (rerun-sdk 0.41) logging pieces: humanoid bodies as their shapes, objects, contacts as
colours, a reference ghost, scalar plots, depth and segmentation images, and a reader for tests.

Layout: a humanoid lives under ``<root>/<body>``, one entity per body of its robot (a
:class:`~dreamwarp.assets.robot.RobotSpec`, every humanoid call takes it as ``robot``; default SMPL-X: 52 entities
named as in :data:`dreamwarp.assets.smplx.BODY_NAMES`). Each body entity holds its geom in the body frame (logged
once) and a per-frame ``Transform3D`` (body -> world, xyzw quaternion). The geoms (:func:`humanoid_shapes`): a
robot of three-hinge bodies (SMPL-X) draws its spec's geoms (``Capsules3D``, ``Ellipsoids3D`` or ``Boxes3D``); a
robot built from its asset (the G1: ``robot.urdf``) draws the shapes Newton builds from that asset, one ``Mesh3D``
per body (:mod:`dreamwarp.viz.newton_shapes`). Contact labels colour the shapes: 1 (touching the object) green,
0 (unconstrained) light grey, -1 (must not touch) muted red (docs/task.md#clip-format label semantics).
An object is one entity with a ``Mesh3D`` (object frame) and a per-frame ``Transform3D``; its
albedo shows the object contact flag.

Per-frame data goes through ``send_columns``: one call per entity for all frames, ~20x faster than
one ``log`` per frame and body (see :func:`log_humanoid_poses`). Colours are only sent on the
frames where they change (Rerun's latest-at semantics keep them in between). Timelines are
``frame`` (sequence) and ``time`` (seconds at the clip rate). A component logged statically always
wins over temporal values in Rerun, so shapes are logged without colour whenever colours vary.
"""

from __future__ import annotations

import functools
import math
import os
import shutil
import socket
import sys
import time
import urllib.parse
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import torch
import trimesh

from dreamwarp.assets.robot import BodySpec, RobotSpec, default_robot

Rgba = tuple[int, int, int, int]
ArrayLike = np.ndarray | torch.Tensor | Sequence[float]


@dataclass(frozen=True)
class RerunStyle:
    """Colours (RGBA 0-255) of the recordings; label meanings from docs/task.md#clip-format."""

    contact_on: Rgba = (40, 200, 80, 255)  # label 1: the body touches the object
    contact_free: Rgba = (205, 205, 205, 255)  # label 0: unconstrained (e.g. feet on the ground)
    contact_off: Rgba = (190, 120, 120, 255)  # label -1: the body must not touch the object
    object_contact: Rgba = (90, 200, 120, 255)  # object contact flag 1
    object_free: Rgba = (160, 165, 190, 255)  # object contact flag 0
    ghost: Rgba = (90, 150, 255, 110)  # reference / FK overlay, translucent blue
    object_axes_length: float = 0.3  # m, axes drawn for an object whose mesh is unavailable


DEFAULT_STYLE = RerunStyle()


class ViewerUnavailable(RuntimeError):
    """A live viewer was asked for but cannot be reached or started here."""


def _np(x: ArrayLike, dtype: type = np.float32) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.ascontiguousarray(np.asarray(x, dtype=dtype))


def time_columns(frames: ArrayLike, fps: float, local_frames: ArrayLike | None = None) -> list[rr.TimeColumn]:
    """Index columns for ``send_columns``: ``frame`` [T] (int), ``time`` = frame / fps seconds,
    and optionally ``clip_frame`` (frame inside its clip when clips follow one another)."""
    f = _np(frames, np.int64).reshape(-1)
    cols = [rr.TimeColumn("frame", sequence=f), rr.TimeColumn("time", duration=f / float(fps))]
    if local_frames is not None:
        cols.append(rr.TimeColumn("clip_frame", sequence=_np(local_frames, np.int64).reshape(-1)))
    return cols


def set_time(rec: rr.RecordingStream, frame: int, fps: float) -> None:
    """Set the stateful ``frame``/``time`` of ``rec`` for row-wise ``rec.log`` calls."""
    rec.set_time("frame", sequence=int(frame))
    rec.set_time("time", duration=int(frame) / float(fps))


# ----------------------------------------------------------------------------- colours


def contact_colors(labels: ArrayLike, style: RerunStyle = DEFAULT_STYLE) -> np.ndarray:
    """Contact labels [..., B] in {-1, 0, 1} (or bool flags: True = touching) -> RGBA uint8 [..., B, 4]."""
    lab = labels.detach().cpu().numpy() if isinstance(labels, torch.Tensor) else np.asarray(labels)
    if lab.dtype == bool:
        lab = lab.astype(np.int64)
    r = np.rint(lab).astype(np.int64)
    if lab.size and (np.abs(lab - r).max() > 1e-3 or r.min() < -1 or r.max() > 1):
        raise ValueError(f"contact labels must be -1, 0 or 1 (or bool); found values in [{lab.min()}, {lab.max()}]")
    palette = np.array([style.contact_off, style.contact_free, style.contact_on], dtype=np.uint8)
    return palette[r + 1]


def object_colors(obj_contact: ArrayLike, style: RerunStyle = DEFAULT_STYLE) -> np.ndarray:
    """Object contact flags [T] in {0, 1} -> RGBA uint8 [T, 4]."""
    flag = np.asarray(_np(obj_contact)) > 0.5
    return np.where(flag[:, None], np.array(style.object_contact, np.uint8), np.array(style.object_free, np.uint8))


def change_rows(values: np.ndarray) -> np.ndarray:
    """Indices of the rows of ``values`` [T, ...] that differ from the previous row (row 0 always)."""
    if len(values) == 0:
        return np.zeros(0, dtype=np.int64)
    flat = values.reshape(len(values), -1)
    return np.flatnonzero(np.concatenate([[True], np.any(flat[1:] != flat[:-1], axis=1)]))


# ----------------------------------------------------------------------------- humanoid


@dataclass(frozen=True)
class BodyShape:
    """A body's geom as a Rerun archetype in the body frame.

    kind: "capsule" (``translation`` = end point a, ``quaternion`` turns +z onto b - a, ``length``
    = |b - a|, ``radius``), "sphere" (``translation`` = centre, ``radius``), "box"
    (``translation`` = centre, ``half_size``) or "mesh" (``vertices`` [V, 3] in the body frame, ``faces`` [F, 3]).
    """

    name: str
    kind: str
    translation: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    length: float = 0.0
    radius: float = 0.0
    half_size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vertices: np.ndarray | None = field(default=None, compare=False, repr=False)  # [V, 3] float32 (mesh)
    faces: np.ndarray | None = field(default=None, compare=False, repr=False)  # [F, 3] uint32 (mesh)

    @property
    def archetype(self) -> type:
        return {"capsule": rr.Capsules3D, "sphere": rr.Ellipsoids3D, "box": rr.Boxes3D, "mesh": rr.Mesh3D}[self.kind]

    def color_columns(self, colors: np.ndarray) -> rr.ComponentColumnList:
        """Per-row colours [R, 4] (RGBA uint8) of this shape for ``send_columns``."""
        if self.kind == "mesh":
            return rr.Mesh3D.columns(albedo_factor=colors)
        return self.archetype.columns(colors=colors)

    def to_rerun(self, color: Rgba | None = None) -> rr.AsComponents:
        """The shape as an archetype (colour included only if given)."""
        colors = None if color is None else [color]
        if self.kind == "mesh":
            return rr.Mesh3D(vertex_positions=self.vertices, triangle_indices=self.faces, albedo_factor=color)
        if self.kind == "capsule":
            return rr.Capsules3D(lengths=[self.length], radii=[self.radius], translations=[self.translation],
                                 quaternions=[self.quaternion], colors=colors, fill_mode="solid")
        if self.kind == "sphere":
            r = self.radius
            return rr.Ellipsoids3D(half_sizes=[(r, r, r)], centers=[self.translation], colors=colors, fill_mode="solid")
        return rr.Boxes3D(half_sizes=[self.half_size], centers=[self.translation], colors=colors, fill_mode="solid")


def quat_z_to(direction: np.ndarray) -> tuple[float, float, float, float]:
    """Shortest-arc xyzw quaternion rotating +z onto ``direction`` (3,)."""
    d = direction / np.linalg.norm(direction)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s = np.linalg.norm(axis)
    if s < 1e-9:
        return (0.0, 0.0, 0.0, 1.0) if d[2] > 0 else (1.0, 0.0, 0.0, 0.0)
    angle = math.atan2(s, d[2])
    ax = axis / s * math.sin(angle / 2)
    return (float(ax[0]), float(ax[1]), float(ax[2]), math.cos(angle / 2))


def humanoid_shapes(robot: RobotSpec | None = None) -> tuple[BodyShape, ...]:
    """The robot's body geoms as Rerun shapes, one per body in body order (default robot: the 52 SMPL-X bodies,
    docs/task.md#humanoid): the spec's geoms, or for a robot built from its asset (``robot.urdf``: the G1) the shapes
    Newton builds from it (:func:`dreamwarp.viz.newton_shapes.asset_body_shapes`, ~1 s once per process)."""
    return _humanoid_shapes(robot or default_robot())


@functools.lru_cache(maxsize=4)
def _humanoid_shapes(robot: RobotSpec) -> tuple[BodyShape, ...]:
    if getattr(robot, "urdf", ""):
        from dreamwarp.viz.newton_shapes import asset_body_shapes

        return asset_body_shapes(robot)
    return tuple(spec_body_shape(b) for b in robot.bodies)


def spec_body_shape(b: BodySpec) -> BodyShape:
    """A spec row's geom (capsule, sphere or box in the body frame) as a Rerun shape."""
    g = b.geom
    if g.kind == "capsule":
        a, e = np.asarray(g.a, float), np.asarray(g.b, float)
        return BodyShape(b.name, "capsule", g.a, quat_z_to(e - a), float(np.linalg.norm(e - a)), g.size[0])
    if g.kind == "sphere":
        return BodyShape(b.name, "sphere", g.a, radius=g.size[0])
    if g.kind == "box":
        return BodyShape(b.name, "box", g.a, half_size=tuple(g.size))
    raise ValueError(f"body {b.name}: unknown geom kind {g.kind!r}")


def _body_ids(bodies: Sequence[int] | None, count: int) -> list[int]:
    """The bodies to log (default all ``count``), checked."""
    ids = list(range(count)) if bodies is None else [int(b) for b in bodies]
    if any(not 0 <= b < count for b in ids):
        raise ValueError(f"body ids {ids} outside [0, {count})")
    return ids


def body_path(root: str, body: str) -> str:
    return f"{root.rstrip('/')}/{body}"


def log_humanoid_shapes(rec: rr.RecordingStream, root: str, *, color: Rgba | None = None,
                        frame: int | None = None, fps: float = 30.0, robot: RobotSpec | None = None,
                        bodies: Sequence[int] | None = None) -> None:
    """Log the robot's body shapes (52 for SMPL-X; only ``bodies`` if given) under ``root/<body>``: static, or at
    ``frame`` (so a later ``Clear`` can remove them). ``color`` fixes their colour (e.g. a ghost); leave it None when
    :func:`log_humanoid_poses` sends contact colours (static colours would override those)."""
    if frame is not None:
        set_time(rec, frame, fps)
    shapes = humanoid_shapes(robot)
    for b in _body_ids(bodies, len(shapes)):
        rec.log(body_path(root, shapes[b].name), shapes[b].to_rerun(color), static=frame is None)


def log_humanoid_poses(
    rec: rr.RecordingStream,
    root: str,
    body_pos: ArrayLike,
    body_quat: ArrayLike,
    frames: ArrayLike,
    fps: float,
    *,
    contact: ArrayLike | None = None,
    color: Rgba | None = None,
    local_frames: ArrayLike | None = None,
    style: RerunStyle = DEFAULT_STYLE,
    robot: RobotSpec | None = None,
    bodies: Sequence[int] | None = None,
) -> None:
    """Per-frame body poses (and contact colours) of one humanoid (``robot``, default the default robot), columnar.

    body_pos [T, B, 3] m, body_quat [T, B, 4] xyzw (world frame; B = the robot's bodies, 52 for SMPL-X), frames
    [T] ints. contact [T, B] labels in {-1, 0, 1} or bool; without labels, ``color`` (if given) is sent at the
    first frame. ``bodies``: log only these body ids (rows of the B given). Two ``send_columns`` per body at most,
    whatever T.
    """
    pos, quat = _np(body_pos), _np(body_quat)
    t = pos.shape[0]
    shapes = humanoid_shapes(robot)
    if pos.shape != (t, len(shapes), 3) or quat.shape != (t, len(shapes), 4):
        raise ValueError(f"expected body_pos [T, {len(shapes)}, 3] and body_quat [T, {len(shapes)}, 4], "
                         f"got {tuple(pos.shape)} and {tuple(quat.shape)}")
    f = _np(frames, np.int64).reshape(-1)
    if len(f) != t:
        raise ValueError(f"{len(f)} frame indices for {t} poses")
    lf = None if local_frames is None else _np(local_frames, np.int64).reshape(-1)
    index = time_columns(f, fps, lf)
    colors = None
    if contact is not None:
        colors = contact_colors(contact, style)  # [T, 52, 4]
        if colors.shape[:2] != (t, len(shapes)):
            raise ValueError(f"expected contact [T={t}, {len(shapes)}], got {tuple(colors.shape[:2])}")
    for b in _body_ids(bodies, len(shapes)):
        s = shapes[b]
        path = body_path(root, s.name)
        rec.send_columns(path, index, rr.Transform3D.columns(translation=pos[:, b], quaternion=quat[:, b]))
        if colors is not None:
            rows = change_rows(colors[:, b])
            rec.send_columns(path, time_columns(f[rows], fps, None if lf is None else lf[rows]),
                             s.color_columns(colors[rows, b]))
        elif color is not None:
            rec.send_columns(path, time_columns(f[:1], fps, None if lf is None else lf[:1]),
                             s.color_columns(np.array([color], np.uint8)))


def log_ghost(rec: rr.RecordingStream, root: str, body_pos: ArrayLike, body_quat: ArrayLike, frames: ArrayLike,
              fps: float, *, shapes_at: int | None = None, local_frames: ArrayLike | None = None,
              style: RerunStyle = DEFAULT_STYLE, robot: RobotSpec | None = None,
              bodies: Sequence[int] | None = None) -> None:
    """A reference humanoid (``robot``'s bodies, or only ``bodies``) in the translucent ghost colour under
    ``root/<body>``: shapes (static, or at frame ``shapes_at``) and poses body_pos [T, B, 3], body_quat [T, B, 4]
    at ``frames``."""
    log_humanoid_shapes(rec, root, color=style.ghost, frame=shapes_at, fps=fps, robot=robot, bodies=bodies)
    log_humanoid_poses(rec, root, body_pos, body_quat, frames, fps, local_frames=local_frames, robot=robot, bodies=bodies)


# ----------------------------------------------------------------------------- objects


def log_object_shape(rec: rr.RecordingStream, path: str, mesh: trimesh.Trimesh | None, *,
                     color: Rgba | None = None, frame: int | None = None, fps: float = 30.0,
                     style: RerunStyle = DEFAULT_STYLE) -> None:
    """Log an object's mesh (object frame) at ``path``, static or at ``frame``. ``mesh=None``
    draws axes instead (an object whose mesh is unavailable)."""
    if frame is not None:
        set_time(rec, frame, fps)
    if mesh is None:
        rec.log(path, rr.TransformAxes3D(style.object_axes_length), static=frame is None)
        return
    rec.log(path, rr.Mesh3D(vertex_positions=_np(mesh.vertices), triangle_indices=_np(mesh.faces, np.uint32),
                            vertex_normals=_np(mesh.vertex_normals), albedo_factor=color), static=frame is None)


def log_object_poses(rec: rr.RecordingStream, path: str, obj_pos: ArrayLike, obj_quat: ArrayLike, frames: ArrayLike,
                     fps: float, *, obj_contact: ArrayLike | None = None, local_frames: ArrayLike | None = None,
                     style: RerunStyle = DEFAULT_STYLE) -> None:
    """Per-frame object pose obj_pos [T, 3], obj_quat [T, 4] (xyzw) and, from obj_contact [T],
    its colour (sent where it changes)."""
    pos, quat = _np(obj_pos), _np(obj_quat)
    f = _np(frames, np.int64).reshape(-1)
    if pos.shape != (len(f), 3) or quat.shape != (len(f), 4):
        raise ValueError(f"expected obj_pos [T={len(f)}, 3] and obj_quat [T, 4], got {tuple(pos.shape)} and {tuple(quat.shape)}")
    lf = None if local_frames is None else _np(local_frames, np.int64).reshape(-1)
    rec.send_columns(path, time_columns(f, fps, lf), rr.Transform3D.columns(translation=pos, quaternion=quat))
    if obj_contact is not None:
        colors = object_colors(obj_contact, style)
        rows = change_rows(colors)
        rec.send_columns(path, time_columns(f[rows], fps, None if lf is None else lf[rows]),
                         rr.Mesh3D.columns(albedo_factor=colors[rows]))


# ----------------------------------------------------------------------------- plots and images


def log_scalars(rec: rr.RecordingStream, path: str, values: ArrayLike, frames: ArrayLike, fps: float, *,
                names: Sequence[str] | None = None, local_frames: ArrayLike | None = None) -> None:
    """A time series at ``path``: values [T] (one series) or [T, K] (K series, e.g. one per world),
    with optional series ``names`` (K)."""
    v = _np(values, np.float64)
    v = v[:, None] if v.ndim == 1 else v
    f = _np(frames, np.int64).reshape(-1)
    if v.ndim != 2 or len(v) != len(f):
        raise ValueError(f"expected values [T={len(f)}] or [T, K], got {tuple(v.shape)}")
    if names is not None:
        if len(names) != v.shape[1]:
            raise ValueError(f"{len(names)} series names for {v.shape[1]} series")
        rec.log(path, rr.SeriesLines(names=list(names)), static=True)
    rec.send_columns(path, time_columns(f, fps, local_frames), rr.Scalars.columns(scalars=v))


def log_depth(rec: rr.RecordingStream, path: str, depth: ArrayLike, frames: ArrayLike, fps: float, *,
              meter: float = 1.0) -> None:
    """Depth images [T, H, W] (float, in units where ``meter`` units = 1 m) at ``path``."""
    d = _np(depth, np.float32)
    f = _np(frames, np.int64).reshape(-1)
    if d.ndim != 3 or len(d) != len(f):
        raise ValueError(f"expected depth [T={len(f)}, H, W], got {tuple(d.shape)}")
    fmt = rr.components.ImageFormat(width=d.shape[2], height=d.shape[1], channel_datatype="F32")
    rec.log(path, rr.DepthImage.from_fields(format=fmt, meter=meter), static=True)
    rec.send_columns(path, time_columns(f, fps), rr.DepthImage.columns(buffer=d.reshape(len(f), -1).view(np.uint8)))


def log_segmentation(rec: rr.RecordingStream, path: str, segmentation: ArrayLike, frames: ArrayLike, fps: float, *,
                     class_names: Sequence[str] | None = None) -> None:
    """Segmentation images [T, H, W] of class ids (0..65535) at ``path``; ``class_names[i]``
    labels id i (an AnnotationContext, so the viewer shows names and stable colours)."""
    raw = segmentation.detach().cpu().numpy() if isinstance(segmentation, torch.Tensor) else np.asarray(segmentation)
    f = _np(frames, np.int64).reshape(-1)
    if raw.ndim != 3 or len(raw) != len(f):
        raise ValueError(f"expected segmentation [T={len(f)}, H, W], got {tuple(raw.shape)}")
    if raw.size and (raw.min() < 0 or raw.max() > 65535):
        raise ValueError(f"segmentation ids must be in [0, 65535], found [{raw.min()}, {raw.max()}]")
    s = np.ascontiguousarray(raw.astype(np.uint16))
    fmt = rr.components.ImageFormat(width=s.shape[2], height=s.shape[1], channel_datatype="U16")
    rec.log(path, rr.SegmentationImage.from_fields(format=fmt), static=True)
    if class_names is not None:
        rec.log(path, rr.AnnotationContext([(i, n) for i, n in enumerate(class_names)]), static=True)
    rec.send_columns(path, time_columns(f, fps), rr.SegmentationImage.columns(buffer=s.reshape(len(f), -1).view(np.uint8)))


# ----------------------------------------------------------------------------- several worlds


@dataclass
class _Frames:
    frames: list[int] = field(default_factory=list)
    data: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def add(self, key: str, value: ArrayLike | None) -> None:
        if value is not None:
            self.data.setdefault(key, []).append(_np(value))

    def get(self, key: str) -> np.ndarray | None:
        rows = self.data.get(key)
        if rows is None:
            return None
        if len(rows) != len(self.frames):
            raise ValueError(f"{key!r} was given at {len(rows)} of {len(self.frames)} recorded frames; give it every time or never")
        return np.stack(rows)


class WorldsLogger:
    """Records N worlds step by step and writes them columnar on :meth:`flush`.

    Entities: ``<root>/world_<i>`` (a static visual offset, ``spacing`` m apart on a grid),
    ``.../humanoid/<body>``, ``.../object``, ``.../reference/<body>`` (ghost), and plots
    ``<root>/plots/<name>`` with one series per world. Call :meth:`append` per step with tensors
    [N, ...] (one device-to-host copy each) and :meth:`flush` e.g. at the end of an episode: each
    flush costs about 2 kB of chunk overhead per entity (~0.2 MB per world) on top of ~1 kB per
    frame and humanoid, so flush rarely. ``robot``: the humanoids' robot (default SMPL-X; B bodies below).
    """

    def __init__(self, rec: rr.RecordingStream, num_worlds: int, fps: float, *, root: str = "/worlds",
                 spacing: float = 2.0, object_meshes: Sequence[trimesh.Trimesh | None] | None = None,
                 style: RerunStyle = DEFAULT_STYLE, robot: RobotSpec | None = None) -> None:
        self.rec, self.num_worlds, self.fps, self.root, self.style = rec, num_worlds, fps, root.rstrip("/"), style
        self.robot = robot
        self._buf = _Frames()
        self._ghost_logged = False
        cols = math.ceil(math.sqrt(num_worlds))
        for i in range(num_worlds):
            offset = (spacing * (i % cols), spacing * (i // cols), 0.0)
            rec.log(self.world_path(i), rr.Transform3D(translation=offset), static=True)
            log_humanoid_shapes(rec, f"{self.world_path(i)}/humanoid", robot=robot)
            if object_meshes is not None:
                log_object_shape(rec, f"{self.world_path(i)}/object", object_meshes[i % len(object_meshes)], style=style)

    def world_path(self, i: int) -> str:
        return f"{self.root}/world_{i}"

    def append(self, frame: int, body_pos: ArrayLike, body_quat: ArrayLike, *, contact: ArrayLike | None = None,
               obj_pos: ArrayLike | None = None, obj_quat: ArrayLike | None = None, obj_contact: ArrayLike | None = None,
               ref_body_pos: ArrayLike | None = None, ref_body_quat: ArrayLike | None = None,
               scalars: dict[str, ArrayLike | float] | None = None) -> None:
        """One step: body_pos [N, B, 3], body_quat [N, B, 4], contact [N, B], obj_pos [N, 3],
        obj_quat [N, 4], obj_contact [N], reference body poses [N, B, 3|4], scalars name -> [N] or a float."""
        b = self._buf
        b.frames.append(int(frame))
        for key, v in (("body_pos", body_pos), ("body_quat", body_quat), ("contact", contact), ("obj_pos", obj_pos),
                       ("obj_quat", obj_quat), ("obj_contact", obj_contact), ("ref_pos", ref_body_pos), ("ref_quat", ref_body_quat)):
            b.add(key, v)
        for name, v in (scalars or {}).items():
            arr = _np(v).reshape(-1)
            b.add(f"scalar/{name}", np.full(self.num_worlds, arr[0], np.float32) if arr.size == 1 else arr)

    def flush(self) -> int:
        """Send the recorded steps; returns how many frames were sent."""
        b, self._buf = self._buf, _Frames()
        if not b.frames:
            return 0
        f = np.asarray(b.frames)
        pos, quat, contact = b.get("body_pos"), b.get("body_quat"), b.get("contact")
        opos, oquat, ocon = b.get("obj_pos"), b.get("obj_quat"), b.get("obj_contact")
        rpos, rquat = b.get("ref_pos"), b.get("ref_quat")
        for i in range(self.num_worlds):
            w = self.world_path(i)
            log_humanoid_poses(self.rec, f"{w}/humanoid", pos[:, i], quat[:, i], f, self.fps,
                               contact=None if contact is None else contact[:, i], style=self.style, robot=self.robot)
            if opos is not None and oquat is not None:
                log_object_poses(self.rec, f"{w}/object", opos[:, i], oquat[:, i], f, self.fps,
                                 obj_contact=None if ocon is None else ocon[:, i], style=self.style)
            if rpos is not None and rquat is not None:
                if self._ghost_logged:
                    log_humanoid_poses(self.rec, f"{w}/reference", rpos[:, i], rquat[:, i], f, self.fps, robot=self.robot)
                else:
                    log_ghost(self.rec, f"{w}/reference", rpos[:, i], rquat[:, i], f, self.fps, style=self.style,
                              robot=self.robot)
        self._ghost_logged |= rpos is not None
        names = [f"world_{i}" for i in range(self.num_worlds)]
        for key in b.data:
            if key.startswith("scalar/"):
                log_scalars(self.rec, f"{self.root}/plots/{key[7:]}", b.get(key), f, self.fps, names=names)
        return len(f)


# ----------------------------------------------------------------------------- recordings and viewers


DEFAULT_GRPC_URL = "rerun+http://127.0.0.1:9876/proxy"
SPAWN_SETTLE_S = 1.0  # s to wait after spawning a viewer before checking that it still listens


def open_recording(application_id: str = "dreamwarp", *, out: str | Path | None = None, spawn: bool = False,
                   connect: str | None = None, serve: bool = False, grpc_port: int = 9876,
                   blueprint: rr.blueprint.Blueprint | None = None) -> rr.RecordingStream:
    """A recording streaming to any of: an ``.rrd`` file, a spawned native viewer, a viewer at
    ``connect`` (URL), a gRPC server for a web viewer (``serve``). World is z-up. ``blueprint``
    is the default layout (the viewer's heuristics otherwise).

    Raises ViewerUnavailable with the reason when a live viewer cannot be used here.
    """
    if not (out is not None or spawn or connect is not None or serve):
        raise ValueError("open_recording needs at least one of out, spawn, connect, serve")
    rec = rr.RecordingStream(application_id)
    rec.set_log_time_enabled(False)  # only our own frame/time timelines, not wall-clock log_time
    rec.set_log_tick_enabled(False)
    sinks: list = []  # viewers first, so a failure leaves no half-written file behind
    if spawn:
        _check_can_spawn()
        try:
            rec.spawn(port=grpc_port, connect=False)  # reuses a viewer already listening on the port
        except Exception as e:  # the bindings raise RuntimeError / OSError on a failed start
            raise ViewerUnavailable(f"could not start the Rerun viewer ({type(e).__name__}: {e})") from e
        url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        time.sleep(SPAWN_SETTLE_S)  # a viewer without a usable display listens briefly, then exits
        try:
            check_viewer_reachable(url)
        except ViewerUnavailable as e:
            raise ViewerUnavailable(f"the spawned Rerun viewer is not running (no usable display?): {e}") from e
        sinks.append(rr.GrpcSink(url))
    if connect is not None:
        url = connect or DEFAULT_GRPC_URL
        check_viewer_reachable(url)
        sinks.append(rr.GrpcSink(url))
    if serve:
        sinks.append(rr.GrpcServerSink(port=grpc_port))
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(out)))
    rec.set_sinks(*sinks, default_blueprint=blueprint)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec


def close_recording(rec: rr.RecordingStream) -> None:
    """Flush everything and close the sinks (writes the .rrd footer)."""
    rec.flush()
    rec.disconnect()


def _check_can_spawn() -> None:
    if shutil.which("rerun") is None:
        raise ViewerUnavailable("no `rerun` viewer executable on PATH (it comes with rerun-sdk); use --out FILE.rrd")
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerUnavailable("no display (neither DISPLAY nor WAYLAND_DISPLAY is set) for a native viewer: "
                                "write a file with --out FILE.rrd, use --serve for a web viewer, or --connect to a "
                                "viewer running on another machine")


def check_viewer_reachable(url: str, timeout: float = 2.0) -> None:
    """Raise ViewerUnavailable unless something listens at the gRPC ``url``'s host and port."""
    parsed = urllib.parse.urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname:
        raise ViewerUnavailable(f"{url!r} is not a Rerun gRPC URL like {DEFAULT_GRPC_URL}")
    port = parsed.port or (443 if parsed.scheme == "rerun+https" else 9876)
    try:
        socket.create_connection((parsed.hostname, port), timeout=timeout).close()
    except OSError as e:
        raise ViewerUnavailable(f"no Rerun viewer listening at {url} ({e}); start one with `rerun` there, "
                                "or write a file with --out FILE.rrd") from e


# reading back: moved to dreamwarp.viz.rrd_read (names kept here for callers of rerun_log)
from dreamwarp.viz.rrd_read import RrdEntity, read_rrd, unpack_rgba  # noqa: F401
