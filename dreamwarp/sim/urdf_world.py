# SPDX-License-Identifier: MIT
"""One world for a URDF robot (the G1, :mod:`dreamwarp.assets.g1`): Newton's ``add_urdf`` plus the object.

The robot comes from its URDF (not from a USD stage as SMPL-X's does: Newton cannot write one and the robot
is not a three-hinge tree): the URDF is read without its visual and mesh collision elements (the asset ships
no visual meshes), each collision mesh is added back as one convex hull of at most 64 vertices (``collision="hull"``,
:mod:`dreamwarp.assets.hull_simplify`, cached), its exact hull (``"exact-hull"``) or its CoACD pieces (``"coacd"``,
cached), every robot shape in the negative collision group (no self-collision), mass and
inertia from the URDF's inertials (shape density 0). Drives: PD position targets with the spec's gains, no
passive stiffness or damping, the spec's armature. The object is authored into a USD stage as in the default
scene (:func:`dreamwarp.sim.scene_usd.author_object`, the ground plane beside it) and loaded into the same
builder after the robot, so the layout is :class:`dreamwarp.sim.world.WorldLayout`'s: robot bodies 0..B-1
(URDF links in depth-first order, fixed links included), the object body B; coordinates 7 + D + 7, DoFs
6 + D + 6. ``SimConfig.scene`` (a user's stage) is not supported for such a robot.
"""

from __future__ import annotations

import functools
import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import newton
import numpy as np
import torch
import trimesh
import warp as wp

from dreamwarp.assets.g1 import UrdfRobotSpec, parse_urdf, rpy_matrix
from dreamwarp.assets.humanoid_newton import HUMANOID_COLLISION_GROUP, HumanoidInfo
from dreamwarp.assets.objects import ObjectAsset
from dreamwarp.sim.config import SimConfig

log = logging.getLogger(__name__)


def _collision_free_urdf(path: Path) -> str:
    """The URDF's text without visual elements and without mesh collisions (added back as hulls)."""
    root = ET.parse(path).getroot()
    for link in root.findall("link"):
        for v in link.findall("visual"):
            link.remove(v)
        for c in link.findall("collision"):
            if c.find("geometry/mesh") is not None:
                link.remove(c)
    return ET.tostring(root, encoding="unicode")


COLLISION_MODES = ("hull", "exact-hull", "coacd")


@functools.lru_cache(maxsize=256)
def _hulls(mesh_file: Path, mode: str) -> tuple[trimesh.Trimesh, ...]:
    """The convex piece(s) of one collision mesh (kept for the process: a second build of the robot reads no STL).

    "hull": its convex hull simplified to at most 64 vertices, cached on disk
    (:func:`dreamwarp.assets.hull_simplify.simplified_hull`); "exact-hull": the full convex hull (Newton's finalize
    spends seconds per hull of thousands of vertices); "coacd": CoACD pieces (cached)."""
    if mode == "hull":
        from dreamwarp.assets.hull_simplify import simplified_hull

        return (simplified_hull(mesh_file).mesh(),)
    if mode not in COLLISION_MODES:
        raise ValueError(f"{mesh_file}: collision mode {mode!r} is not one of {COLLISION_MODES}")
    mesh = trimesh.load(mesh_file, force="mesh")
    if mode == "coacd":
        from dreamwarp.assets.convex_decomposition import convex_decomposition

        return tuple(convex_decomposition(mesh))
    return (mesh.convex_hull,)


def add_urdf_robot(b: newton.ModelBuilder, robot: UrdfRobotSpec, cfg: SimConfig) -> None:
    """Add ``robot`` to ``b`` (see the module docstring; a ``.xml`` file is read by ``add_mjcf``: the hand-less G1,
    primitive geoms); RuntimeError when Newton's layout is not the spec's."""
    path = Path(robot.urdf)
    if not path.is_file():
        raise FileNotFoundError(f"robot {robot.name!r}: URDF {path} not found")
    start = b.body_count
    xform = wp.transform((0.0, 0.0, robot.init_root_height), wp.quat_identity())
    mjcf = path.suffix.lower() == ".xml"
    if mjcf:  # the hand-less G1: primitive collision geoms, no meshes
        b.add_mjcf(str(path), floating=True, enable_self_collisions=False, xform=xform)
    else:
        b.add_urdf(_collision_free_urdf(path), floating=True, enable_self_collisions=False, joint_ordering="dfs",
                   xform=xform)
    names = [b.body_label[i].rsplit("/", 1)[-1] for i in range(start, b.body_count)]
    if tuple(names) != robot.body_names:
        raise RuntimeError(f"{path}: Newton ordered the links {names[:4]}..., the spec {robot.body_names[:4]}...")
    if b.joint_dof_count - 6 != robot.num_dofs:
        raise RuntimeError(f"{path}: Newton made {b.joint_dof_count - 6} joint DoFs, the spec has {robot.num_dofs}")
    for d in range(robot.num_dofs):
        k = 6 + d
        b.joint_target_ke[k], b.joint_target_kd[k] = robot.dof_kp[d], robot.dof_kd[d]
        b.joint_stiffness[k] = b.joint_damping[k] = 0.0
        b.joint_armature[k] = robot.armature
        b.joint_target_mode[k] = int(newton.JointTargetMode.POSITION)
    for s in range(b.shape_count):  # the URDF's boxes and cylinders
        b.shape_collision_group[s] = HUMANOID_COLLISION_GROUP
        b.shape_margin[s] = 0.0
        b.shape_gap[s] = cfg.contact_gap
        b.shape_material_mu[s] = cfg.humanoid_friction
    shape_cfg = newton.ModelBuilder.ShapeConfig(density=0.0, mu=cfg.humanoid_friction, margin=0.0, gap=cfg.contact_gap,
                                                collision_group=HUMANOID_COLLISION_GROUP)
    if mjcf:
        return
    links, _ = parse_urdf(path)
    for body, link in enumerate(links):
        for kind, xyz, rpy, data in link.collisions:
            if kind != "mesh":
                continue
            xf = wp.transform(tuple(xyz), wp.quat(*_quat(rpy_matrix(rpy))))
            for i, h in enumerate(_hulls(path.parent / "meshes" / data[0], robot.collision)):
                b.add_shape_convex_hull(start + body, xform=xf, cfg=shape_cfg, label=f"{robot.name}/{link.name}/hull_{i}",
                                        mesh=newton.Mesh(np.float32(h.vertices), np.int32(h.faces).ravel()))


def _quat(m: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    return tuple(float(v) for v in Rotation.from_matrix(m).as_quat())


def _object_stage(obj: ObjectAsset, cfg: SimConfig):
    """A stage with only the object at its default rest pose (as the default scene places it)."""
    from pxr import UsdGeom

    from dreamwarp.assets.humanoid_usd import new_stage
    from dreamwarp.sim.scene_usd import (
        MATERIALS,
        WORLD,
        _bind,
        _material,
        author_object,
    )
    from dreamwarp.sim.world import object_rest_pose

    stage = new_stage()
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, WORLD).GetPrim())
    UsdGeom.Scope.Define(stage, MATERIALS)
    m_o = _material(stage, "object", cfg.object_friction, cfg.object_restitution)
    collision = "primitives" if obj.primitives is not None else "hull"
    _bind(author_object(stage, obj, object_rest_pose(obj, cfg.object_start_x), cfg, collision=collision, visual=False), m_o)
    return stage


def build_urdf_world(robot: UrdfRobotSpec, cfg: SimConfig, obj: ObjectAsset):
    """(template builder, SceneInfo) of one world: ``robot`` + ``obj``, the ground as a description."""
    from dreamwarp.sim.scene_check import SceneError, _inherited_materials
    from dreamwarp.sim.scene_usd import (
        OBJECT,
        GroundInfo,
        SceneInfo,
        _ensure_newton_usd,
    )
    from dreamwarp.sim.world import OBJECT_GROUP, WorldLayout

    if cfg.scene is not None:
        raise SceneError(f"robot {robot.name!r} is built from its URDF: --scene {cfg.scene} is not supported for it")
    b = newton.ModelBuilder(gravity=(0.0, 0.0, float(cfg.gravity)))
    add_urdf_robot(b, robot, cfg)
    nb = robot.num_bodies
    _ensure_newton_usd()
    stage = _object_stage(obj, cfg)
    res = b.add_usd(stage, enable_self_collisions=False)
    _inherited_materials(stage, b, res["path_shape_map"])
    obj_body = res["path_body_map"][OBJECT]
    for s in range(b.shape_count):
        if b.shape_body[s] == obj_body:
            b.shape_collision_group[s] = OBJECT_GROUP
    offsets = torch.tensor([list(b.joint_X_p[j])[:3] for j in range(nb)], dtype=torch.float32)
    offsets[0] = 0.0
    shape_ids = tuple(next((s for s in range(b.shape_count) if b.shape_body[s] == body), -1) for body in range(nb))
    hum = HumanoidInfo(label=robot.name, body_start=0, joint_start=0, coord_start=0, dof_start=0, shape_ids=shape_ids,
                       articulation=b.joint_articulation[0], offsets=offsets, root_height=robot.init_root_height,
                       mass=float(sum(b.body_mass[:nb])), robot=robot)
    q = list(b.body_q[obj_body])
    layout = WorldLayout(
        humanoid=hum, object_name=obj.name, object_body=obj_body,
        object_shapes=tuple(s for s in range(b.shape_count)
                            if b.shape_body[s] == obj_body and b.shape_flags[s] & int(newton.ShapeFlags.COLLIDE_SHAPES)),
        bodies=b.body_count, joints=b.joint_count, coords=b.joint_coord_count, dofs=b.joint_dof_count,
        shapes=b.shape_count, articulations=b.articulation_count,
        object_start_pos=tuple(float(v) for v in q[:3]), object_start_quat=tuple(float(v) for v in q[3:7]))
    source = f"{robot.urdf} + object {obj.name}"
    if obj_body != nb:
        raise SceneError(f"{source}: the object did not load as body {nb} after the robot (got {obj_body})")
    layout.check(source)
    ground = GroundInfo("/World/ground", 0.0, cfg.ground_friction, cfg.ground_restitution, cfg.contact_gap)
    names = robot.body_names + (obj.name,)
    info = SceneInfo(source=source, humanoid_path=robot.name, humanoid_body_ids=tuple(range(nb)), object_path=OBJECT,
                     object_name=obj.name, object_body=obj_body, body_paths=tuple(b.body_label), body_names=names,
                     obstacle_shapes=(), ground=ground, humanoid=hum, layout=layout, shape_paths=dict(res["path_shape_map"]))
    return b, info

