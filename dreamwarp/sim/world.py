# SPDX-License-Identifier: MIT
"""One world's content, built from a USD stage (docs/simulator.md#model): the simulator's single world builder.

:func:`build_world` takes the stage ``SimConfig.scene`` names (a stage the user authored: ``train-teacher
--scene F.usda``, ``eval --scene``), or else the default stage of the object: the shipped
``scenes/humanoid_<object>.usda`` where that file is the stage these settings give (generic skeleton, the
default robot, :class:`SimConfig`'s default materials and placement), otherwise the same stage authored in
memory by :func:`dreamwarp.sim.scene_usd.author_scene` (with the run's skeleton, robot and settings;
procedural objects collide through their boxes, other objects through their convex hull(s)). The stage is
checked and loaded by :func:`dreamwarp.sim.scene_usd.load_scene`; :func:`world_layout` reads the indices of
the loaded world. The ground comes back as a description (the simulator adds one shared plane after
``replicate``, docs/simulator.md#model); static obstacles stay in the template and are copied into every world.

A user's stage is simulated as authored: its humanoid (which must be the run's robot), the object's placement,
mass, materials and colliders, obstacles and ground; SimConfig's material, density and placement fields only
shape the default stage.

Per-world layout (identical in every world, :class:`WorldLayout`), for a humanoid of B bodies and
D = 3 (B - 1) hinges (SMPL-X: B = 52, D = 153): bodies 0..B-1 humanoid, B the object; joints 0
humanoid free root, 1..B-1 D6, B object free joint; coordinates 0..6 root, 7..7+D-1 hinges, then 7
object; DoFs 0..5 root, 6..6+D-1 hinges, then 6 object (SMPL-X: 53 bodies, 167 coordinates, 165 DoFs).
A URDF robot (the G1: ``RobotSpec.urdf``, one DoF per revolute joint) is built by
:func:`dreamwarp.sim.urdf_world.build_urdf_world` instead (Newton's URDF importer, the object from USD; same layout).
One object type per simulator: MuJoCo-Warp batches worlds of a single MjModel, so all worlds must
have the same shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from dreamwarp.assets.humanoid_newton import FREE_COORDS, FREE_DOFS, HumanoidInfo
from dreamwarp.assets.objects import ObjectAsset
from dreamwarp.assets.robot import RobotSpec, default_robot
from dreamwarp.rotations import quat_apply
from dreamwarp.sim.config import SimConfig

if TYPE_CHECKING:
    import newton

    from dreamwarp.sim.scene_usd import SceneInfo

log = logging.getLogger(__name__)

OBJECT_GROUP = 1  # positive collision group: collides with the humanoid (negative group) and the ground
Y_UP_TO_Z_UP = (float(np.sin(np.pi / 4)), 0.0, 0.0, float(np.cos(np.pi / 4)))  # +90 deg about x (xyzw)
SCENES = Path(__file__).resolve().parents[2] / "scenes"  # the shipped default scenes (a source checkout)
# SimConfig fields that shape the default stage (author_scene); the shipped scenes were written with their defaults
AUTHORED_FIELDS = ("gravity", "humanoid_friction", "ground_friction", "ground_restitution", "object_friction",
                   "object_restitution", "object_density", "object_start_x", "object_max_hull_vertices", "contact_gap")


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


def world_layout(b: newton.ModelBuilder, robot: RobotSpec, humanoid_path: str, object_body: int | None,
                 object_name: str | None, where: str) -> tuple[HumanoidInfo, WorldLayout | None]:
    """The humanoid's and the world's indices in a loaded one-world builder (the humanoid's bodies first, in
    table order: :func:`dreamwarp.sim.scene_usd.load_scene` checks that). ``where`` names the stage in errors."""
    import newton

    from dreamwarp.sim.scene_check import SceneError

    nb = robot.num_bodies
    offsets = torch.tensor([list(b.joint_X_p[j])[:3] for j in range(nb)], dtype=torch.float32)
    offsets[0] = 0.0
    shape_ids = []
    for body in range(nb):
        ids = [s for s in range(b.shape_count) if b.shape_body[s] == body]
        shape_ids.append(ids[0] if len(ids) == 1 else -1)
    hum = HumanoidInfo(label=humanoid_path, body_start=0, joint_start=0, coord_start=0, dof_start=0,
                       shape_ids=tuple(shape_ids), articulation=b.joint_articulation[0], offsets=offsets,
                       root_height=float(b.joint_q[2]), mass=float(sum(b.body_mass[:nb])), robot=robot)
    if np.abs(np.array(b.body_com[0])).max() > 1e-6:
        raise SceneError(f"{where}: the humanoid root's centre of mass is not at its origin (root_lin_vel would not "
                         "be the origin's velocity)")
    if object_body is None:
        return hum, None
    q = list(b.body_q[object_body])
    layout = WorldLayout(
        humanoid=hum, object_name=object_name, object_body=object_body,
        object_shapes=tuple(s for s in range(b.shape_count)
                            if b.shape_body[s] == object_body and b.shape_flags[s] & int(newton.ShapeFlags.COLLIDE_SHAPES)),
        bodies=b.body_count, joints=b.joint_count, coords=b.joint_coord_count, dofs=b.joint_dof_count,
        shapes=b.shape_count, articulations=b.articulation_count,
        object_start_pos=tuple(float(v) for v in q[:3]), object_start_quat=tuple(float(v) for v in q[3:7]))
    if object_body != nb or (layout.bodies, layout.coords, layout.dofs, layout.articulations) != layout.expected_counts():
        raise SceneError(f"{where}: the object did not load as one free body after the humanoid: world layout has "
                         f"{layout.bodies} bodies, {layout.dofs} DoFs, {layout.articulations} articulations, object body "
                         f"{object_body}")
    return hum, layout


def _is_builtin_procedural(obj: ObjectAsset) -> bool:
    """``obj`` is one of the embedded procedural objects, unchanged (what the shipped scenes hold)."""
    from dreamwarp.assets.objects import get_object

    if obj.kind != "procedural":
        return False
    try:
        ref = get_object(obj.name)
    except Exception:  # noqa: BLE001 (not an embedded object name)
        return False
    return ref.kind == "procedural" and ref.primitives == obj.primitives and ref.density == obj.density


def default_scene(cfg: SimConfig, obj: ObjectAsset, offsets: torch.Tensor | None = None, robot: RobotSpec | None = None):
    """The default stage of one world (see the module docstring): the shipped scene's path where it applies,
    else the stage authored in memory."""
    from dreamwarp.sim.scene_usd import author_scene

    robot = robot or default_robot()
    shipped = SCENES / f"humanoid_{obj.name}.usda"
    base = SimConfig()
    if (offsets is None and robot == default_robot() and _is_builtin_procedural(obj) and shipped.is_file()
            and all(getattr(cfg, f) == getattr(base, f) for f in AUTHORED_FIELDS)):
        return shipped
    collision = "primitives" if obj.primitives is not None else "hull"
    return author_scene(obj, cfg=cfg, offsets=offsets, collision=collision, visual=False, robot=robot)


def build_world(cfg: SimConfig, obj: ObjectAsset, offsets: torch.Tensor | None = None,
                robot: RobotSpec | None = None) -> tuple[newton.ModelBuilder, SceneInfo]:
    """The template builder of one world and what it holds (``info.layout``: :class:`WorldLayout`, ``info.ground``:
    the ground plane, ``info.source``: the stage), from ``cfg.scene`` or the default stage (module docstring).

    obj: the object the run tracks (a user's stage must hold it). offsets: the humanoid's joint offsets [B, 3]
    for the default stage (None: the table's skeleton); a user's stage keeps its own skeleton.
    """
    from dreamwarp.sim.scene_check import SceneError
    from dreamwarp.sim.scene_usd import load_scene

    robot = robot or default_robot()
    if getattr(robot, "urdf", None):  # a URDF robot (the G1): Newton's URDF importer, the object from USD
        from dreamwarp.sim.urdf_world import build_urdf_world

        if offsets is not None:
            log.debug("robot %s is built from its URDF: the clips' fitted skeleton is not used", robot.name)
        return build_urdf_world(robot, cfg, obj)
    if cfg.scene is not None:
        if offsets is not None:
            log.warning("scene %s: its humanoid is simulated as authored (its own skeleton), not with the skeleton "
                        "fitted to the clips' subject", cfg.scene)
        source = Path(cfg.scene)
    else:
        source = default_scene(cfg, obj, offsets, robot)
    b, info = load_scene(source, robot=robot)
    if info.layout is None:
        raise SceneError(f"{info.source}: no object (a rigid body besides the humanoid): a world holds the humanoid "
                         "and one object")
    if info.object_name != obj.name:
        raise SceneError(f"{info.source}: its object is {info.object_name!r}, the run tracks {obj.name!r} (the clips' "
                         "object): author the scene for that object (dreamwarp scene author --object NAME)")
    if info.ground is None:
        raise SceneError(f"{info.source}: no ground plane (a UsdGeom.Plane collider without a rigid body)")
    info.layout.check(str(info.source))
    return b, info
