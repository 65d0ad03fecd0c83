# SPDX-License-Identifier: MIT
"""The robot is data: :class:`RobotSpec` describes a humanoid for every layer.

One spec is built from a humanoid's asset (:data:`dreamwarp.assets.smplx.SMPLX` today, a G1 later) and
passed to the simulator (its Newton build), the state shapes, the task terms' configs, the kernels
(interaction graph, contact features, camera mount) and the evaluation. Nothing outside the asset
module that builds a spec names the humanoid's bodies or counts; :func:`default_robot` is the spec
used when a caller gives none (SMPL-X), so call sites stay short.

A spec holds the body table (:class:`BodySpec` rows in tree order: name, parent, joint offset,
collision geom, density, PD gains, hinge ranges in degrees), the joint armature, the body sets of
the task (key, contact, left / right hand, "no-hand", feet), the camera mount body, the DoFs of the
B.5 knee quirk, and, for a robot that tracks the clip format's SMPL-X bodies through a subset of
them, ``clip_body_ids`` (which clip body each of its bodies follows; ``None`` = the clip's own bodies).

Joints: the root floats (a free joint); every other body hangs from its parent by three hinges
about its local x, y, z axes composing as R = Rx Ry Rz, so DoF ``(b - 1) * 3 + axis`` belongs to
body ``b >= 1`` (body-major, axis-minor; docs/conventions.md#joint-representation).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

HINGE_AXES = ("x", "y", "z")  # three hinges per joint, R = Rx Ry Rz (Newton's D6 angular axes order)


@dataclass(frozen=True)
class Geom:
    """One collision geom in its body's frame.

    kind: ``capsule`` (``a``, ``b`` end points of the segment, ``size`` = (radius,)),
    ``sphere`` (``a`` = centre, ``size`` = (radius,)) or ``box`` (``a`` = centre,
    ``size`` = half extents). Boxes are axis-aligned in the body frame.
    """

    kind: str
    a: tuple[float, float, float]
    b: tuple[float, float, float] | None
    size: tuple[float, ...]

    def volume(self) -> float:
        """Geom volume in m^3 (capsule = cylinder + sphere, as MuJoCo computes it)."""
        if self.kind == "sphere":
            return 4.0 / 3.0 * math.pi * self.size[0] ** 3
        if self.kind == "box":
            hx, hy, hz = self.size
            return 8.0 * hx * hy * hz
        r = self.size[0]
        length = math.dist(self.a, self.b)
        return math.pi * r * r * length + 4.0 / 3.0 * math.pi * r**3


@dataclass(frozen=True)
class BodySpec:
    """One body: joint offset in the parent frame (m, rest pose), geom, density (kg/m^3), PD gains of its
    three hinges and their ranges (degrees)."""

    name: str
    parent: str | None
    offset: tuple[float, float, float]
    geom: Geom
    density: float
    kp: float
    kd: float
    range_lo_deg: tuple[float, float, float]
    range_hi_deg: tuple[float, float, float]

    @property
    def mass(self) -> float:
        return self.density * self.geom.volume()


def capsule(fromto: tuple[float, ...], r: float) -> Geom:
    return Geom("capsule", tuple(fromto[:3]), tuple(fromto[3:]), (r,))


def sphere(centre: tuple[float, ...], r: float) -> Geom:
    return Geom("sphere", tuple(centre), None, (r,))


def box(centre: tuple[float, ...], half: tuple[float, ...]) -> Geom:
    return Geom("box", tuple(centre), None, tuple(half))


@dataclass(frozen=True)
class RobotSpec:
    """A humanoid as data (see the module docstring). Body ids index :attr:`bodies`; DoF ids index
    the 3 x (bodies - 1) hinges."""

    name: str
    bodies: tuple[BodySpec, ...]
    key_body_ids: tuple[int, ...]  # tracked bodies: key-body errors, r_p, IG pairs (docs/task.md#humanoid)
    contact_body_ids: tuple[int, ...]  # bodies whose contacts are observed and rewarded (r_cg)
    left_hand_ids: tuple[int, ...]  # hand contact reward and termination
    right_hand_ids: tuple[int, ...]
    no_hand_body_ids: tuple[int, ...]  # teacher observation item 8 ("other" bodies without the fingers)
    foot_body_ids: tuple[int, ...]  # ankles and toes (r_p weight 1 with RewardConfig.ankle_weight_quirk off)
    camera_mount_body: int = 0  # the depth camera's body (G.5: the root)
    knee_quirk_dofs: tuple[int, ...] = ()  # B.5: DoFs whose action scale is the knee quirk's
    armature: float = 0.02  # every hinge
    clip_body_ids: tuple[int, ...] | None = None  # clip (SMPL-X) body each body follows; None = the clip's own
    # term-config values of this robot: ((config class name, ((field, value), ...)), ...), applied by for_robot to
    # fields still at their class default (the G1's termination height, camera offset, reward body set)
    config_overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()

    def __post_init__(self) -> None:
        names = [b.name for b in self.bodies]
        if not names:
            raise ValueError(f"robot {self.name!r}: no bodies")
        if len(set(names)) != len(names):
            raise ValueError(f"robot {self.name!r}: duplicate body names")
        if self.bodies[0].parent is not None or any(b.parent is None for b in self.bodies[1:]):
            raise ValueError(f"robot {self.name!r}: body 0 must be the root (no parent), every other body needs one")
        for i, b in enumerate(self.bodies[1:], start=1):
            if b.parent not in names[:i]:
                raise ValueError(f"robot {self.name!r}: body {b.name!r} has parent {b.parent!r}, which is not an earlier body")
        n = len(names)
        for field in ("key_body_ids", "contact_body_ids", "left_hand_ids", "right_hand_ids", "no_hand_body_ids", "foot_body_ids"):
            ids = getattr(self, field)
            if any(not 0 <= i < n for i in ids):
                raise ValueError(f"robot {self.name!r}: {field} {ids} outside [0, {n})")
        if not self.key_body_ids:
            raise ValueError(f"robot {self.name!r}: key_body_ids is empty")
        if not 0 <= self.camera_mount_body < n:
            raise ValueError(f"robot {self.name!r}: camera_mount_body {self.camera_mount_body} outside [0, {n})")
        if any(not 0 <= d < self.num_dofs for d in self.knee_quirk_dofs):
            raise ValueError(f"robot {self.name!r}: knee_quirk_dofs {self.knee_quirk_dofs} outside [0, {self.num_dofs})")
        if self.clip_body_ids is not None and len(self.clip_body_ids) != n:
            raise ValueError(f"robot {self.name!r}: clip_body_ids has {len(self.clip_body_ids)} entries, one per body ({n}) needed")

    # ------------------------------------------------------------------ derived
    @functools.cached_property
    def body_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bodies)

    @functools.cached_property
    def parents(self) -> tuple[int, ...]:
        """Parent body index of each body (-1 for the root)."""
        return tuple(-1 if b.parent is None else self.body_names.index(b.parent) for b in self.bodies)

    @property
    def num_bodies(self) -> int:
        return len(self.bodies)

    @property
    def num_joints(self) -> int:
        """Three-hinge joints (every body but the root)."""
        return len(self.bodies) - 1

    @property
    def num_dofs(self) -> int:
        return len(HINGE_AXES) * self.num_joints

    @functools.cached_property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(f"{b.name}_{ax}" for b in self.bodies[1:] for ax in HINGE_AXES)

    def body_index(self, name: str) -> int:
        """Index of a body by name, with a clear error."""
        try:
            return self.body_names.index(name)
        except ValueError:
            raise KeyError(f"unknown {self.name} body {name!r}; bodies are {', '.join(self.body_names)}") from None

    def generic_offsets(self, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> torch.Tensor:
        """Joint offsets of the table's skeleton, [B, 3]; row 0 is zero."""
        return torch.tensor([b.offset for b in self.bodies], dtype=dtype, device=device)

    def pd_gains(self, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """Per-DoF PD gains (kp [D], kd [D]) in DoF order."""
        kp = torch.tensor([b.kp for b in self.bodies[1:] for _ in HINGE_AXES], dtype=dtype, device=device)
        kd = torch.tensor([b.kd for b in self.bodies[1:] for _ in HINGE_AXES], dtype=dtype, device=device)
        return kp, kd

    def dof_limits(self, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """Per-DoF joint ranges in radians (lo [D], hi [D]) in DoF order."""
        lo = torch.tensor([v for b in self.bodies[1:] for v in b.range_lo_deg], dtype=dtype, device=device)
        hi = torch.tensor([v for b in self.bodies[1:] for v in b.range_hi_deg], dtype=dtype, device=device)
        return torch.deg2rad(lo), torch.deg2rad(hi)

    def total_mass(self) -> float:
        """Sum of the bodies' geom masses (kg)."""
        return sum(b.mass for b in self.bodies)

    def action_offset_scale(self, *, offset_quirk: bool = True, offset_quirk_threshold: float = 0.1, knee_quirk: bool = True,
                            knee_scale: float = 5.0, knee_dofs: tuple[int, ...] | None = None, dtype: torch.dtype = torch.float32,
                            device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """The B.5 PD action mapping of this robot (docs/task.md#actions): per-DoF offset [D] and scale [D],
        offset = (hi + lo) / 2 and scale = (hi - lo) / 2 from the joint ranges, then the reference's quirks:
        |offset| > threshold -> offset 0, scale = scale[0]; ``knee_dofs`` (default :attr:`knee_quirk_dofs`)
        get scale ``knee_scale``."""
        lo, hi = self.dof_limits(torch.float64)
        offset = 0.5 * (hi + lo)
        scale = 0.5 * (hi - lo)
        if offset_quirk:
            big = offset.abs() > offset_quirk_threshold
            scale = torch.where(big, scale[0], scale)
            offset = torch.where(big, torch.zeros_like(offset), offset)
        if knee_quirk:
            for d in self.knee_quirk_dofs if knee_dofs is None else knee_dofs:
                if not 0 <= d < self.num_dofs:
                    raise ValueError(f"knee DoF index {d} outside 0..{self.num_dofs - 1} of robot {self.name!r}")
                scale[d] = knee_scale
        return offset.to(device=device, dtype=dtype), scale.to(device=device, dtype=dtype)


def default_robot() -> RobotSpec:
    """The robot of every call that names none: the SMPL-X humanoid (:data:`dreamwarp.assets.smplx.SMPLX`)."""
    from dreamwarp.assets.smplx import SMPLX

    return SMPLX


def for_robot(cfg: Any, robot: RobotSpec, fields: Mapping[str, str]) -> Any:
    """A copy of the (dataclass) config ``cfg`` for ``robot``: each config field of ``fields`` (config field ->
    RobotSpec attribute) that still holds the default robot's value takes ``robot``'s; a field set to anything
    else was chosen on purpose and is kept, and must then fit ``robot`` (ids < its body count). Then the robot's
    :attr:`RobotSpec.config_overrides` for this config class apply to fields still at the class default."""
    base = default_robot()
    changes = {}
    overrides = dict(robot.config_overrides).get(type(cfg).__name__, ())
    if overrides:
        defaults = type(cfg)()
        changes.update({k: v for k, v in overrides if getattr(cfg, k) == getattr(defaults, k)})
    for name, attr in fields.items():
        value = getattr(cfg, name)
        if value == getattr(base, attr):
            changes[name] = getattr(robot, attr)
        elif isinstance(value, tuple) and attr.endswith("_ids") and any(not 0 <= i < robot.num_bodies for i in value):
            raise ValueError(f"{type(cfg).__name__}.{name} = {value} names bodies outside robot {robot.name!r} "
                             f"({robot.num_bodies} bodies)")
    return dataclasses.replace(cfg, **changes) if changes else cfg
