# SPDX-License-Identifier: MIT
"""A humanoid as Newton bodies, joints and shapes, built from its :class:`dreamwarp.assets.robot.RobotSpec`
table (default: the SMPL-X table of :mod:`dreamwarp.assets.smplx`, not its MJCF).

Layout inside the builder (``info`` gives the start indices):

* the robot's bodies in table order (root first; 52 for SMPL-X);
* joint 0 is a free joint (7 coordinates: position, xyzw quaternion; 6 DoF: linear velocity of the
  pelvis centre of mass = its origin, world frame, then angular velocity, world frame);
* joints 1..51 are D6 joints with three angular axes x, y, z in the parent's joint frame. Newton
  composes them as intrinsic x-y-z, R = Rx(a) Ry(b) Rz(c) (``compute_3d_rotational_dofs``), which
  is :func:`dreamwarp.rotations.quat_from_euler_xyz` (checked by the FK test), so the 153 hinge
  coordinates follow :data:`dreamwarp.assets.smplx.DOF_NAMES`, the clip's column order;
* PD position drives with ``target_ke/kd = kp/kd`` (docs/simulator.md#pitfalls: MJCF stiffness/damping
  are Isaac Gym drive gains), ``JointTargetMode.POSITION`` and no passive stiffness or damping;
  limits from the table's ranges; armature 0.02 (omomo.xml);
* one shape per body from the table's geom (capsule, sphere, box) with the table's density, so
  the masses are the MJCF's (74.07 kg); shape margin 0 (docs/simulator.md#model).

Self-collision is off (InterMimic col_filter 1, docs/task.md#humanoid) by giving every humanoid shape the
negative collision group ``-1``: Newton's rule is that a negative group collides with everything
except the same negative group, so the humanoid still touches the ground and the object (groups
>= 1), and no 1,377 filter pairs per world are needed (what ``add_mjcf`` generates instead).

Subject skeletons: ``offsets`` [B, 3] replaces the joint offsets. Geoms then follow the bones:
a capsule of a body with exactly one child (thigh, shin, arm segments, spine, finger phalanges)
is mapped by the similarity that takes the generic bone vector onto the fitted one (rotation
about the joint plus stretch along the bone, radius kept); spheres, boxes and the capsules of
branching bodies (Chest) keep their table placement. With the generic offsets the map is the
identity. ``geoms="table"`` keeps every geom as in the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

import newton
from dreamwarp.assets.robot import HINGE_AXES, Geom, RobotSpec, default_robot

HUMANOID_COLLISION_GROUP = -1  # negative group: collides with all but itself (no self-collision)
DEFAULT_FRICTION = 1.0  # omomo.xml gives no friction: MuJoCo's default geom friction 1.0
FREE_COORDS = 7  # free joint: position (3) + xyzw quaternion (4)
FREE_DOFS = 6  # linear (3) + angular (3) velocity
_AXIS_VECTORS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class HumanoidInfo:
    """Where :func:`add_humanoid` put the humanoid inside its builder.

    Body ``b`` of the table is builder body ``body_start + b``; its joint is ``joint_start + b``
    (joint 0 = free root). Coordinates: root ``coord_start .. +7``, hinges ``coord_start + 7 ..
    + 160``; DoFs: root ``dof_start .. +6``, hinges ``dof_start + 6 .. + 159``.
    """

    label: str
    body_start: int
    joint_start: int
    coord_start: int
    dof_start: int
    shape_ids: tuple[int, ...]  # one per body, table order
    articulation: int
    offsets: torch.Tensor  # [B, 3] joint offsets used
    root_height: float  # pelvis height that puts the lowest geom on z = 0 in the T-pose
    mass: float  # kg, sum of the shapes' masses
    robot: RobotSpec  # the humanoid's description (body table, body sets)

    @property
    def num_bodies(self) -> int:
        return self.robot.num_bodies

    @property
    def num_dofs(self) -> int:
        """Hinge DoFs (153 for SMPL-X)."""
        return self.robot.num_dofs

    @property
    def hinge_coord_start(self) -> int:
        return self.coord_start + FREE_COORDS

    @property
    def hinge_dof_start(self) -> int:
        return self.dof_start + FREE_DOFS


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation (xyzw) taking +z onto the unit vector ``d``."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -1.0 + 1e-12:  # antiparallel: half a turn about x
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return q / np.linalg.norm(q)


def _rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """3x3 shortest-arc rotation taking direction ``u`` onto direction ``v``."""
    u = u / np.linalg.norm(u)
    v = v / np.linalg.norm(v)
    axis = np.cross(u, v)
    s = np.linalg.norm(axis)
    c = float(np.dot(u, v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return 2.0 * np.outer(perp, perp) - np.eye(3)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def bone_map(generic_bone: np.ndarray, fitted_bone: np.ndarray) -> np.ndarray:
    """3x3 map that stretches along the generic bone by |fitted|/|generic| and then rotates it onto
    the fitted bone (fixes the joint at the origin); identity when the bones are equal."""
    g = np.asarray(generic_bone, dtype=np.float64)
    f = np.asarray(fitted_bone, dtype=np.float64)
    gn, fn = np.linalg.norm(g), np.linalg.norm(f)
    if gn < 1e-9 or fn < 1e-9:
        return np.eye(3)
    gh = g / gn
    stretch = np.eye(3) + (fn / gn - 1.0) * np.outer(gh, gh)
    return _rotation_between(g, f) @ stretch


def _single_children(parents: tuple[int, ...]) -> dict[int, int]:
    """Body index -> its only child, for bodies with exactly one child."""
    kids: dict[int, list[int]] = {}
    for b, p in enumerate(parents):
        if p >= 0:
            kids.setdefault(p, []).append(b)
    return {p: c[0] for p, c in kids.items() if len(c) == 1}


def body_geoms(offsets: torch.Tensor | None = None, geoms: str = "follow", robot: RobotSpec | None = None) -> list[Geom]:
    """The robot's geoms (body frames, 52 for SMPL-X) for a skeleton; see the module docstring for ``geoms``."""
    robot = robot or default_robot()
    table = [b.geom for b in robot.bodies]
    if offsets is None or geoms == "table":
        return table
    if geoms != "follow":
        raise ValueError(f"geoms must be 'follow' or 'table', got {geoms!r}")
    gen = robot.generic_offsets(dtype=torch.float64).numpy()
    fit = offsets.detach().to("cpu", torch.float64).numpy()
    out = list(table)
    for b, child in _single_children(robot.parents).items():
        g = table[b]
        if g.kind != "capsule":
            continue
        m = bone_map(gen[child], fit[child])
        a = tuple(float(x) for x in m @ np.asarray(g.a))
        e = tuple(float(x) for x in m @ np.asarray(g.b))
        out[b] = Geom("capsule", a, e, g.size)
    return out


def _geom_lowest_z(g: Geom) -> float:
    """Lowest z of a geom in its body frame (bodies are unrotated in the T-pose)."""
    if g.kind == "sphere":
        return g.a[2] - g.size[0]
    if g.kind == "box":
        return g.a[2] - g.size[2]
    return min(g.a[2], g.b[2]) - g.size[0]


def tpose_root_height(offsets: torch.Tensor, geoms: list[Geom], parents: tuple[int, ...] | None = None) -> float:
    """Pelvis height at which the lowest geom of the T-pose touches z = 0 (m); parents: the robot's (default robot's)."""
    parents = default_robot().parents if parents is None else parents
    off = offsets.detach().to("cpu", torch.float64).numpy()
    nb = len(parents)
    pos = np.zeros((nb, 3))
    for b in range(1, nb):
        pos[b] = pos[parents[b]] + off[b]
    return float(-min(pos[b, 2] + _geom_lowest_z(geoms[b]) for b in range(nb)))


def _add_geom(builder: newton.ModelBuilder, body: int, g: Geom, cfg: newton.ModelBuilder.ShapeConfig, label: str) -> int:
    if g.kind == "sphere":
        return builder.add_shape_sphere(body, xform=wp.transform(g.a, wp.quat_identity()), radius=g.size[0], cfg=cfg, label=label)
    if g.kind == "box":
        hx, hy, hz = g.size
        return builder.add_shape_box(body, xform=wp.transform(g.a, wp.quat_identity()), hx=hx, hy=hy, hz=hz, cfg=cfg, label=label)
    if g.kind == "capsule":
        a, b = np.asarray(g.a, dtype=np.float64), np.asarray(g.b, dtype=np.float64)
        seg = b - a
        length = float(np.linalg.norm(seg))
        if seg[2] < 0.0:  # a capsule is symmetric: pick the direction nearer +z (rotation nearer identity)
            seg = -seg
        q = _quat_z_to(seg / length) if length > 1e-12 else np.array([0.0, 0.0, 0.0, 1.0])
        xf = wp.transform(tuple(0.5 * (a + b)), wp.quat(*q))  # capsule axis = local z
        return builder.add_shape_capsule(body, xform=xf, radius=g.size[0], half_height=0.5 * length, cfg=cfg, label=label)
    raise ValueError(f"unknown geom kind {g.kind!r}")


def add_humanoid(
    builder: newton.ModelBuilder,
    offsets: torch.Tensor | None = None,
    *,
    xform: wp.transform | None = None,
    label: str = "humanoid",
    geoms: str = "follow",
    friction: float = DEFAULT_FRICTION,
    armature: float | None = None,
    collision_group: int = HUMANOID_COLLISION_GROUP,
    gap: float | None = None,
    robot: RobotSpec | None = None,
) -> HumanoidInfo:
    """Add the humanoid ``robot`` (default: the default robot, SMPL-X) to ``builder`` and return where it went.

    offsets: joint offsets [B, 3] (row 0 ignored); None = the table's (generic) skeleton.
    armature: every hinge's (None: the robot's).
    xform: pelvis pose in the builder frame; None = T-pose standing on z = 0 at the origin.
    geoms: "follow" (capsules follow fitted bones) or "table" (geoms as in the table).
    gap: contact detection distance beyond the surface (m); None = the builder's ``rigid_gap``.
    """
    robot = robot or default_robot()
    nb, parents = robot.num_bodies, robot.parents
    armature = robot.armature if armature is None else armature
    if offsets is None:
        offsets = robot.generic_offsets(dtype=torch.float64)
    offsets = offsets.detach().to("cpu", torch.float64)
    if tuple(offsets.shape) != (nb, 3):
        raise ValueError(f"offsets must be [{nb}, 3] for robot {robot.name!r}, got {list(offsets.shape)}")
    if not torch.isfinite(offsets).all():
        raise ValueError("offsets contain non-finite values")
    if collision_group >= 0:
        raise ValueError("collision_group must be negative (no self-collision); see the module docstring")
    gs = body_geoms(offsets, geoms, robot)
    root_height = tpose_root_height(offsets, gs, parents)
    if xform is None:
        xform = wp.transform((0.0, 0.0, root_height), wp.quat_identity())
    root = wp.transform(*xform)

    body_start = builder.body_count
    joint_start = builder.joint_count
    coord_start = builder.joint_coord_count
    dof_start = builder.joint_dof_count
    off = offsets.numpy()

    # T-pose world transforms: bodies are unrotated relative to the root
    world = [root]
    for b in range(1, nb):
        world.append(wp.transform_multiply(world[parents[b]], wp.transform(tuple(off[b]), wp.quat_identity())))

    bodies, joints, shapes = [], [], []
    for b, spec in enumerate(robot.bodies):
        body = builder.add_link(xform=world[b], label=f"{label}/{spec.name}")
        bodies.append(body)
        cfg = newton.ModelBuilder.ShapeConfig(
            density=spec.density, mu=friction, margin=0.0, gap=gap, collision_group=collision_group
        )
        shapes.append(_add_geom(builder, body, gs[b], cfg, f"{label}/{spec.name}/geom"))
        if b == 0:
            joints.append(builder.add_joint_free(body, label=f"{label}/{spec.name}"))
            continue
        lo = [math.radians(v) for v in spec.range_lo_deg]
        hi = [math.radians(v) for v in spec.range_hi_deg]
        axes = [
            newton.ModelBuilder.JointDofConfig(
                axis=_AXIS_VECTORS[ax],
                limit_lower=lo[i],
                limit_upper=hi[i],
                target_ke=spec.kp,
                target_kd=spec.kd,
                stiffness=0.0,
                damping=0.0,
                armature=armature,
                actuator_mode=newton.JointTargetMode.POSITION,
            )
            for i, ax in enumerate(HINGE_AXES)
        ]
        joints.append(
            builder.add_joint_d6(
                bodies[parents[b]],
                body,
                angular_axes=axes,
                parent_xform=wp.transform(tuple(off[b]), wp.quat_identity()),
                child_xform=wp.transform_identity(),
                label=f"{label}/{spec.name}",
            )
        )
    articulation = builder.articulation_count
    builder.add_articulation(joints, label=label)

    if bodies != list(range(body_start, body_start + nb)) or joints != list(range(joint_start, joint_start + nb)):
        raise RuntimeError("Newton did not place the humanoid's bodies/joints contiguously")
    return HumanoidInfo(
        label=label,
        body_start=body_start,
        joint_start=joint_start,
        coord_start=coord_start,
        dof_start=dof_start,
        shape_ids=tuple(shapes),
        articulation=articulation,
        offsets=offsets.to(torch.float32),
        root_height=root_height,
        mass=float(sum(builder.body_mass[b] for b in bodies)),
        robot=robot,
    )
