# SPDX-License-Identifier: MIT
"""One world's content: the humanoid and one object, nothing else (the ground is added to the
scene after ``replicate``, as a global shape shared by all worlds; docs/simulator.md#model).

Per-world layout (identical in every world, :class:`WorldLayout`), for a humanoid of B bodies and
D = 3 (B - 1) hinges (SMPL-X: B = 52, D = 153): bodies 0..B-1 humanoid, B the object; joints 0
humanoid free root, 1..B-1 D6, B object free joint; coordinates 0..6 root, 7..7+D-1 hinges, then 7
object; DoFs 0..5 root, 6..6+D-1 hinges, then 6 object (SMPL-X: 53 bodies, 167 coordinates, 165 DoFs).

The object collides through its ObjectAsset's pieces: boxes for procedural objects, otherwise its
convex hull(s) (``ObjectAsset.collision_hulls``), mass = density x hull volume (docs/task.md#objects).
One object type per simulator: MuJoCo-Warp batches worlds of a single MjModel, so all worlds must
have the same shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

import newton
from dreamwarp.assets.humanoid_newton import FREE_COORDS, FREE_DOFS, HumanoidInfo, add_humanoid
from dreamwarp.assets.objects import ObjectAsset
from dreamwarp.assets.robot import RobotSpec
from dreamwarp.rotations import quat_apply
from dreamwarp.sim.config import SimConfig

OBJECT_GROUP = 1  # positive collision group: collides with the humanoid (negative group) and the ground
Y_UP_TO_Z_UP = (float(np.sin(np.pi / 4)), 0.0, 0.0, float(np.cos(np.pi / 4)))  # +90 deg about x (xyzw)


@dataclass(frozen=True)
class WorldLayout:
    """Index layout of one world (see the module docstring); counts are per world."""

    humanoid: HumanoidInfo
    object_name: str
    object_body: int
    object_shapes: tuple[int, ...]
    bodies: int
    joints: int
    coords: int
    dofs: int
    shapes: int
    articulations: int
    object_start_pos: tuple[float, float, float]
    object_start_quat: tuple[float, float, float, float]  # xyzw

    @property
    def robot(self) -> RobotSpec:
        return self.humanoid.robot

    @property
    def num_dofs(self) -> int:
        """Hinge DoFs of the humanoid (153 for SMPL-X)."""
        return self.humanoid.num_dofs

    @property
    def hinge_coords(self) -> slice:
        s = self.humanoid.hinge_coord_start
        return slice(s, s + self.num_dofs)

    @property
    def hinge_dofs(self) -> slice:
        s = self.humanoid.hinge_dof_start
        return slice(s, s + self.num_dofs)

    @property
    def object_coord(self) -> int:
        return self.humanoid.coord_start + FREE_COORDS + self.num_dofs

    @property
    def object_dof(self) -> int:
        return self.humanoid.dof_start + FREE_DOFS + self.num_dofs

    def expected_counts(self) -> tuple[int, int, int, int]:
        """(bodies, coordinates, DoFs, articulations) of a humanoid + one free object world."""
        d = self.num_dofs
        return self.humanoid.num_bodies + 1, 2 * FREE_COORDS + d, 2 * FREE_DOFS + d, 2

    def check(self, where: str) -> None:
        """RuntimeError unless the counts are those of the humanoid + one free object."""
        got = (self.bodies, self.coords, self.dofs, self.articulations)
        if got != self.expected_counts():
            raise RuntimeError(f"{where}: world layout (bodies, coords, dofs, articulations) {got}, expected "
                               f"{self.expected_counts()} for robot {self.robot.name!r} + one free object")


def object_rest_pose(obj: ObjectAsset, x: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """A pose that stands the object upright on z = 0 at (x, 0): Y-up scans are turned Z-up."""
    quat = (0.0, 0.0, 0.0, 1.0) if obj.kind == "procedural" else Y_UP_TO_Z_UP
    v = torch.as_tensor(np.asarray(obj.mesh.vertices), dtype=torch.float64)
    z = quat_apply(torch.tensor(quat, dtype=torch.float64).expand(len(v), 4), v)[:, 2]
    return (float(x), 0.0, float(-z.min()) + 1e-3), quat


def add_object(builder: newton.ModelBuilder, obj: ObjectAsset, cfg: SimConfig) -> tuple[int, tuple[int, ...], tuple, tuple]:
    """Add the object as a free body; returns (body, shapes, start position, start quaternion)."""
    density = cfg.object_density if cfg.object_density is not None else obj.density
    if not density > 0:
        raise ValueError(f"object {obj.name!r}: density must be > 0, got {density}")
    pos, quat = object_rest_pose(obj, cfg.object_start_x)
    body = builder.add_body(xform=wp.transform(pos, wp.quat(*quat)), label=f"object/{obj.name}")
    shape_cfg = newton.ModelBuilder.ShapeConfig(
        density=density, mu=cfg.object_friction, restitution=cfg.object_restitution, margin=0.0, gap=cfg.contact_gap,
        collision_group=OBJECT_GROUP,
    )
    shapes = []
    if obj.primitives is not None:
        for i, p in enumerate(obj.primitives):
            hx, hy, hz = p.half_extents
            xf = wp.transform(tuple(p.center), wp.quat(*p.quat_xyzw))
            shapes.append(builder.add_shape_box(body, xform=xf, hx=hx, hy=hy, hz=hz, cfg=shape_cfg, label=f"object/{obj.name}/box{i}"))
    else:
        for i, hull in enumerate(obj.collision_hulls()):
            mesh = newton.Mesh(
                np.asarray(hull.vertices, dtype=np.float32),
                np.asarray(hull.faces, dtype=np.int32).ravel(),
                maxhullvert=cfg.object_max_hull_vertices,
            )
            shapes.append(builder.add_shape_convex_hull(body, mesh=mesh, cfg=shape_cfg, label=f"object/{obj.name}/hull{i}"))
    if not builder.body_mass[body] > 0:
        raise ValueError(f"object {obj.name!r}: its collision pieces have no volume (mass {builder.body_mass[body]})")
    return body, tuple(shapes), pos, quat


def build_world(cfg: SimConfig, obj: ObjectAsset, offsets: torch.Tensor | None = None,
                robot: RobotSpec | None = None) -> tuple[newton.ModelBuilder, WorldLayout]:
    """The template builder of one world (humanoid ``robot``, default the default robot, + object) and its layout.

    offsets: the humanoid's joint offsets [B, 3] (generic if None); every world shares them.
    """
    b = newton.ModelBuilder(gravity=(0.0, 0.0, cfg.gravity))
    info = add_humanoid(b, offsets, label="humanoid", friction=cfg.humanoid_friction, gap=cfg.contact_gap, robot=robot)
    if np.abs(np.array(b.body_com[info.body_start])).max() > 1e-9:
        raise RuntimeError("the pelvis centre of mass is not at its origin: root_lin_vel would not be the origin's velocity")
    body, shapes, pos, quat = add_object(b, obj, cfg)
    if body != info.body_start + info.num_bodies:
        raise RuntimeError("object body is not right after the humanoid")
    layout = WorldLayout(
        humanoid=info,
        object_name=obj.name,
        object_body=body,
        object_shapes=shapes,
        bodies=b.body_count,
        joints=b.joint_count,
        coords=b.joint_coord_count,
        dofs=b.joint_dof_count,
        shapes=b.shape_count,
        articulations=b.articulation_count,
        object_start_pos=pos,
        object_start_quat=quat,
    )
    layout.check("build_world")
    return b, layout
