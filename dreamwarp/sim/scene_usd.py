# SPDX-License-Identifier: MIT
"""Scenes in USD (docs/simulator.md#usd-scenes): author a world (humanoid + one object + ground) as a UsdPhysics
stage, and load any such stage, checked first, into a Newton builder for one world. The simulator builds its
worlds this way only (:func:`dreamwarp.sim.world.build_world`).

Authored layout (``/World`` is the default prim)::

    /World/PhysicsScene        gravity -z 9.81 (docs/conventions.md#frames)
    /World/PhysicsMaterials/{humanoid,object,ground}
    /World/ground              Plane collider, static (no rigid body)
    /World/humanoid            the articulation of :mod:`dreamwarp.assets.humanoid_usd`
    /World/object              rigid body, MassAPI density, ``dreamwarp:objectName``
    /World/object/collision/*  procedural: Cube per box; points proxy: its hull; mesh: CoACD hulls
                               (or its single hull) as Mesh with MeshCollisionAPI "convexHull"
    /World/object/visual       the scan (mesh objects; no collision)

Materials (the numbers of :class:`dreamwarp.sim.config.SimConfig`, the same as the Newton humanoid builder
:func:`dreamwarp.assets.humanoid_newton.add_humanoid`): humanoid friction 1.0 (omomo.xml gives none: MuJoCo's default), object friction 0.6 and
restitution 0.05 (InterMimic ``_build_target``, docs/task.md#objects), ground friction 0.9 static and dynamic and
restitution 0.7 (InterMimic omomo_train, docs/task.md#objects). Newton reads the dynamic friction; MuJoCo ignores
restitution. Every collider has Newton contact margin 0 and gap ``SimConfig.contact_gap`` (0.02 m,
InterMimic's contact_offset, docs/simulator.md#contacts). Object mass is density (200, docs/task.md#objects) x the volume of its collision pieces,
as Isaac Gym applied the density to the V-HACD pieces.

:func:`load_scene` brings the ground back as :class:`GroundInfo` (not a builder shape), because
the simulator adds one ground plane shared by all worlds after ``replicate`` (docs/simulator.md#model);
static obstacles stay in the builder and are copied into every world.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from dreamwarp.assets.convex_decomposition import CoacdParams, convex_decomposition
from dreamwarp.assets.humanoid_usd import author_humanoid, contact_offsets, new_stage, schema_attr, set_pose
from dreamwarp.assets.objects import ObjectAsset, get_object
from dreamwarp.assets.robot import RobotSpec, default_robot
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.scene_check import SceneError, _Found, _inherited_materials, _physics_material, check_stage, open_stage

__all__ = ["SceneError", "SceneInfo", "GroundInfo", "author_scene", "author_object", "write_stage", "check_stage", "open_stage", "load_scene"]

if TYPE_CHECKING:
    from dreamwarp.assets.humanoid_newton import HumanoidInfo
    from dreamwarp.sim.world import WorldLayout

WORLD = "/World"
PHYSICS_SCENE = f"{WORLD}/PhysicsScene"
MATERIALS = f"{WORLD}/PhysicsMaterials"
GROUND = f"{WORLD}/ground"
HUMANOID = f"{WORLD}/humanoid"
OBJECT = f"{WORLD}/object"
OBJECT_NAME_ATTR = "dreamwarp:objectName"
COLLISION_MODES = ("auto", "primitives", "hull", "coacd")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GroundInfo:
    """The stage's ground plane (removed from the builder; the simulator adds a shared one)."""

    path: str
    height: float
    friction: float
    restitution: float
    gap: float | None = None  # newton:contactGap (m), None = unset


@dataclass
class SceneInfo:
    """What :func:`load_scene` found: names and builder indices of one world.

    body_paths/body_names: per builder body (names are the prims' names, the humanoid's are its
    RobotSpec's body names). layout: the world's WorldLayout (None when the stage holds no object).
    """

    source: str
    humanoid_path: str
    humanoid_body_ids: tuple[int, ...]
    object_path: str | None
    object_name: str | None
    object_body: int | None
    body_paths: tuple[str, ...]
    body_names: tuple[str, ...]
    obstacle_shapes: tuple[int, ...]
    ground: GroundInfo | None
    humanoid: HumanoidInfo
    layout: WorldLayout | None = None
    shape_paths: dict[str, int] = field(default_factory=dict)


# ---------------------------------------------------------------- authoring


def _material(stage, name: str, friction: float, restitution: float):
    from pxr import UsdPhysics, UsdShade

    mat = UsdShade.Material.Define(stage, f"{MATERIALS}/{name}")
    api = UsdPhysics.MaterialAPI.Apply(mat.GetPrim())
    api.CreateStaticFrictionAttr(float(friction))
    api.CreateDynamicFrictionAttr(float(friction))
    api.CreateRestitutionAttr(float(restitution))
    return mat


def _bind(prim, material) -> None:
    """Bind ``material`` (physics purpose) on every collider at or below ``prim``.

    Newton's importer reads only a collider's own binding, not one inherited from an ancestor.
    """
    from pxr import Usd, UsdPhysics, UsdShade

    for p in Usd.PrimRange(prim):
        if p.HasAPI(UsdPhysics.CollisionAPI):
            UsdShade.MaterialBindingAPI.Apply(p).Bind(material, UsdShade.Tokens.weakerThanDescendants, "physics")


def _author_mesh(stage, path: str, mesh: trimesh.Trimesh, *, collider: bool, max_hull_vertices: int,
                 gap: float | None = None):
    from pxr import Gf, Sdf, UsdGeom, UsdPhysics, Vt

    m = UsdGeom.Mesh.Define(stage, path)
    v = np.asarray(mesh.vertices, dtype=np.float32)
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v))
    m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, dtype=np.int32)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(mesh.faces, dtype=np.int32).ravel()))
    m.CreateExtentAttr([Gf.Vec3f(*map(float, v.min(0))), Gf.Vec3f(*map(float, v.max(0)))])
    m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    prim = m.GetPrim()
    if collider:
        m.CreatePurposeAttr(UsdGeom.Tokens.guide)  # physics only; the visual mesh is drawn
        UsdPhysics.CollisionAPI.Apply(prim)
        UsdPhysics.MeshCollisionAPI.Apply(prim).CreateApproximationAttr(UsdPhysics.Tokens.convexHull)
        contact_offsets(prim, gap)
        prim.AddAppliedSchema("NewtonMeshCollisionAPI")
        schema_attr(prim, "newton:maxHullVertices", Sdf.ValueTypeNames.Int, int(max_hull_vertices), uniform=True)
    return prim


def _object_pieces(obj: ObjectAsset, collision: str, coacd_params, cache_dir) -> tuple[str, list]:
    if collision not in COLLISION_MODES:
        raise ValueError(f"collision must be one of {COLLISION_MODES}, got {collision!r}")
    if collision == "auto":
        collision = {"procedural": "primitives", "points_proxy": "hull"}.get(obj.kind, "coacd")
    if collision == "primitives":
        if obj.primitives is None:
            raise ValueError(f"object {obj.name!r} ({obj.kind}) has no primitives; use 'hull' or 'coacd'")
        return collision, list(obj.primitives)
    if collision == "hull" or obj.primitives is not None:
        return "hull", obj.collision_hulls() if obj.primitives is None else [obj.mesh.convex_hull]
    return collision, convex_decomposition(obj.mesh, coacd_params, cache_dir)


def author_object(stage, obj: ObjectAsset, pose, cfg: SimConfig, *, path: str = OBJECT, collision: str = "auto",
                  coacd_params: CoacdParams | None = None, cache_dir=None, visual: bool = True):
    """The object as a rigid body at ``pose`` = ((x, y, z), (qx, qy, qz, qw)); returns its prim."""
    from pxr import Sdf, UsdGeom, UsdPhysics

    (px, py, pz), (qx, qy, qz, qw) = pose
    x = UsdGeom.Xform.Define(stage, path)
    set_pose(x, translate=(px, py, pz), orient_wxyz=(qw, qx, qy, qz))
    prim = x.GetPrim()
    UsdPhysics.RigidBodyAPI.Apply(prim)
    density = cfg.object_density if cfg.object_density is not None else obj.density
    UsdPhysics.MassAPI.Apply(prim).CreateDensityAttr(float(density))
    prim.CreateAttribute(OBJECT_NAME_ATTR, Sdf.ValueTypeNames.String).Set(obj.name)
    UsdGeom.Scope.Define(stage, f"{path}/collision")
    mode, pieces = _object_pieces(obj, collision, coacd_params, cache_dir)
    if mode == "primitives":
        for i, p in enumerate(pieces):
            c = UsdGeom.Cube.Define(stage, f"{path}/collision/box_{i:02d}")
            c.CreateSizeAttr(1.0)
            c.CreateExtentAttr([(-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)])
            bx, by, bz, bw = p.quat_xyzw
            set_pose(c, translate=p.center, orient_wxyz=(bw, bx, by, bz), scale=[2.0 * h for h in p.half_extents])
            UsdPhysics.CollisionAPI.Apply(c.GetPrim())
            contact_offsets(c.GetPrim(), cfg.contact_gap)
    else:
        for i, hull in enumerate(pieces):
            _author_mesh(stage, f"{path}/collision/hull_{i:03d}", hull, collider=True,
                         max_hull_vertices=cfg.object_max_hull_vertices, gap=cfg.contact_gap)
        if visual:
            _author_mesh(stage, f"{path}/visual", obj.mesh, collider=False, max_hull_vertices=0)
    return prim


def author_scene(obj: ObjectAsset | str, *, cfg: SimConfig | None = None, assets_dir=None, offsets=None,
                 object_pose=None, collision: str = "auto", coacd_params: CoacdParams | None = None,
                 cache_dir=None, visual: bool = True, robot: RobotSpec | None = None):
    """A stage (in memory) holding the default world for ``obj``: humanoid standing at the origin,
    the object upright on the floor ``cfg.object_start_x`` in front.

    collision: "auto" (procedural: boxes, points proxy: its hull, mesh: CoACD), "hull", "coacd".
    """
    from pxr import Gf, Sdf, UsdGeom, UsdPhysics

    from dreamwarp.sim.world import object_rest_pose

    cfg = cfg or SimConfig()
    if isinstance(obj, str):
        obj = get_object(obj, assets_dir)
    stage = new_stage()
    world = UsdGeom.Xform.Define(stage, WORLD)
    stage.SetDefaultPrim(world.GetPrim())
    scene = UsdPhysics.Scene.Define(stage, PHYSICS_SCENE)
    scene.CreateGravityDirectionAttr(Gf.Vec3f(0.0, 0.0, -1.0 if cfg.gravity <= 0 else 1.0))
    scene.CreateGravityMagnitudeAttr(abs(float(cfg.gravity)))
    scene.GetPrim().AddAppliedSchema("NewtonSceneAPI")
    schema_attr(scene.GetPrim(), "newton:timeStepsPerSecond", Sdf.ValueTypeNames.Int, round(1.0 / cfg.physics_dt),
                uniform=True)
    UsdGeom.Scope.Define(stage, MATERIALS)
    m_h = _material(stage, "humanoid", cfg.humanoid_friction, 0.0)
    m_o = _material(stage, "object", cfg.object_friction, cfg.object_restitution)
    m_g = _material(stage, "ground", cfg.ground_friction, cfg.ground_restitution)

    ground = UsdGeom.Plane.Define(stage, GROUND)
    ground.CreateAxisAttr(UsdGeom.Tokens.z)
    ground.CreateWidthAttr(20.0)
    ground.CreateLengthAttr(20.0)
    UsdPhysics.CollisionAPI.Apply(ground.GetPrim())
    contact_offsets(ground.GetPrim(), cfg.contact_gap)
    _bind(ground.GetPrim(), m_g)

    _bind(author_humanoid(stage, HUMANOID, offsets=offsets, gap=cfg.contact_gap, robot=robot), m_h)
    pose = object_pose or object_rest_pose(obj, cfg.object_start_x)
    _bind(author_object(stage, obj, pose, cfg, collision=collision, coacd_params=coacd_params,
                        cache_dir=cache_dir, visual=visual), m_o)
    return stage


# Authored doubles are written with this many significant digits (machine-independent scene files): a pose computed on
# another machine (libm, SIMD) can differ in the 16th digit (0.9374620339243531 vs 0.937462033924353),
# which made the written text, and so the check that scenes/*.usda are current, machine-dependent.
# 9 digits keep ~1e-9 relative precision, far below the float32 the simulator uses.
USDA_DOUBLE_DIGITS = 9
_DOUBLE_TYPES = frozenset({"double", "double2", "double3", "double4", "quatd", "point3d", "vector3d", "normal3d",
                           "color3d", "color4d", "texCoord2d", "texCoord3d", "matrix2d", "matrix3d", "matrix4d",
                           "frame4d"})


def round_sig(x: float, digits: int = USDA_DOUBLE_DIGITS) -> float:
    """``x`` rounded to ``digits`` significant digits (and -0.0 written as 0.0)."""
    return float(f"{float(x):.{digits}g}") + 0.0


def _round_double_value(v, digits: int):
    """A double-precision USD value (scalar, Gf vector/quaternion/matrix or Vt array of them) rounded."""
    from pxr import Gf

    if isinstance(v, float):
        return round_sig(v, digits)
    if isinstance(v, Gf.Quatd):
        return Gf.Quatd(round_sig(v.GetReal(), digits), Gf.Vec3d(*(round_sig(c, digits) for c in v.GetImaginary())))
    if hasattr(v, "FromNumpy"):  # Vt arrays
        a = np.asarray(v, dtype=np.float64)
        return type(v).FromNumpy(np.vectorize(lambda c: round_sig(c, digits), otypes=[np.float64])(a))
    a = np.asarray(v, dtype=np.float64)  # Gf vectors and matrices
    flat = [round_sig(c, digits) for c in a.ravel()]
    return type(v)(*(flat if a.ndim == 1 else [flat[i:i + a.shape[1]] for i in range(0, len(flat), a.shape[1])]))


def round_layer_doubles(layer, digits: int = USDA_DOUBLE_DIGITS) -> None:
    """Round every double-typed attribute value (defaults and time samples) of ``layer`` in place."""
    from pxr import Sdf

    def visit(path):
        spec = layer.GetAttributeAtPath(path) if path.IsPropertyPath() else None
        if spec is None or str(spec.typeName.scalarType) not in _DOUBLE_TYPES:
            return
        if spec.HasDefaultValue() and spec.default is not None:
            spec.default = _round_double_value(spec.default, digits)
        for t in layer.ListTimeSamplesForPath(path):
            layer.SetTimeSample(path, t, _round_double_value(layer.QueryTimeSample(path, t), digits))

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)


def write_stage(stage, path: str | Path) -> Path:
    """Write ``stage``'s root layer as text (.usda), doubles rounded to :data:`USDA_DOUBLE_DIGITS`
    significant digits so that the text is the same on every machine; ``stage`` is not modified."""
    from pxr import Sdf

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.TransferContent(stage.GetRootLayer())
    round_layer_doubles(layer)
    if not layer.Export(str(path)):
        raise OSError(f"{path}: USD could not write the stage")
    return path


# ---------------------------------------------------------------- checking

def _ensure_newton_usd():
    try:
        import newton_usd_schemas  # noqa: F401  (registers Newton's schemas with USD; add_usd needs it)
    except ImportError as e:
        raise SceneError("loading USD into Newton needs the package newton-usd-schemas "
                         "(pip install newton-usd-schemas==0.6.0, part of newton[importers])") from e


def _post_check(b, found: _Found, robot: RobotSpec) -> None:
    """Newton's result must be the simulator's layout: bodies/joints in table order, FREE + D6 x,y,z."""
    import newton

    BODY_NAMES, PARENTS = robot.body_names, robot.parents  # noqa: N806

    got = [b.body_label[i] for i in range(min(len(BODY_NAMES), b.body_count))]
    want = [found.humanoid_bodies[n] for n in BODY_NAMES]
    if got != want:
        k = next(i for i, (g, w) in enumerate(zip(got + [""] * len(want), want)) if g != w)
        raise SceneError(f"{found.humanoid_root}: Newton ordered body {k} as {got[k] if k < len(got) else 'nothing'}, "
                         f"the table needs {want[k]}: name the joint prims so that they sort in table order "
                         "(J01_L_Hip, J02_L_Knee, ...; Newton walks the tree depth-first in path order)")
    if b.joint_type[0] != newton.JointType.FREE or b.joint_child[0] != 0:
        raise SceneError(f"{want[0]}: the humanoid root must float (a FREE joint); found joint type {b.joint_type[0]}")
    axes = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    for j in range(1, len(BODY_NAMES)):  # joint j moves body j
        i, label = j, b.joint_label[j]
        ok = (b.joint_type[j] == newton.JointType.D6 and b.joint_child[j] == i and b.joint_parent[j] == PARENTS[i]
              and b.joint_dof_dim[j] == (0, 3))
        d0 = b.joint_qd_start[j]
        if ok:
            ok = all(np.allclose(b.joint_axis[d0 + k], axes[k], atol=1e-6) for k in range(3))
        if not ok:
            raise SceneError(f"{label}: unsupported joint for {BODY_NAMES[i]}: Newton made it type "
                             f"{b.joint_type[j]} with DoFs {b.joint_dof_dim[j]}; the humanoid needs a D6 with "
                             "angular axes x, y, z in this order and no linear axis")
        for k in range(3):
            if not b.joint_target_ke[d0 + k] > 0.0:
                raise SceneError(f"{label}: no angular drive stiffness on {('rotX', 'rotY', 'rotZ')[k]} "
                                 "(PhysicsDriveAPI with stiffness > 0): the humanoid is PD-driven")


def _fix_collisions(b, nh: int, object_body: int | None) -> None:
    """Self-collision as add_humanoid does it: humanoid shapes in the negative group, no pair list.

    Newton's USD importer realises ``newton:selfCollisionEnabled = false`` as explicit filter pairs
    between all humanoid shapes; add_humanoid uses group -1 instead. Parent-child pairs (joint
    collision filtering, as add_joint does) are kept.
    """
    from dreamwarp.assets.humanoid_newton import HUMANOID_COLLISION_GROUP
    from dreamwarp.sim.world import OBJECT_GROUP

    shape_body = list(b.shape_body)
    hum = {s for s, body in enumerate(shape_body) if 0 <= body < nh}
    for s in hum:
        b.shape_collision_group[s] = HUMANOID_COLLISION_GROUP
    if object_body is not None:
        for s, body in enumerate(shape_body):
            if body == object_body:
                b.shape_collision_group[s] = OBJECT_GROUP
    linked = {(b.joint_parent[j], b.joint_child[j]) for j in range(b.joint_count) if b.joint_parent[j] >= 0}
    linked |= {(c, p) for p, c in linked}
    keep, seen = [], set()
    for s0, s1 in b.shape_collision_filter_pairs:
        key = (min(s0, s1), max(s0, s1))
        if key in seen or (s0 in hum and s1 in hum and (shape_body[s0], shape_body[s1]) not in linked):
            continue
        seen.add(key)
        keep.append((s0, s1))
    b.shape_collision_filter_pairs[:] = keep


def load_scene(source, *, include_ground: bool = False, verbose: bool = False, robot: RobotSpec | None = None):
    """Validate a stage (path or Usd.Stage) and load it into a new Newton builder for one world.

    Returns (builder, SceneInfo). Raises SceneError naming the prim for: no humanoid articulation,
    a dynamic body without collision, missing mass, an unsupported joint; also for a humanoid
    whose bodies or joints Newton would not lay out in the table's order and types.
    include_ground: keep the ground plane in the builder (default: only report it in info.ground,
    for the simulator's shared plane). robot: the humanoid the stage must hold (default: the default robot).
    """
    import re

    import newton
    from pxr import UsdGeom

    robot = robot or default_robot()
    BODY_NAMES = robot.body_names  # noqa: N806
    stage, name = open_stage(source)
    found = check_stage(stage, name, robot)
    _ensure_newton_usd()
    ground = None
    if found.grounds:
        gp = stage.GetPrimAtPath(found.grounds[0])
        api = _physics_material(gp, inherited=True)
        mu = float(api.GetDynamicFrictionAttr().Get()) if api else float(newton.ModelBuilder.ShapeConfig().mu)
        rest = float(api.GetRestitutionAttr().Get()) if api else 0.0
        z = float(UsdGeom.XformCache().GetLocalToWorldTransform(gp).ExtractTranslation()[2])
        gap_attr = gp.GetAttribute("newton:contactGap")
        gap = float(gap_attr.Get()) if gap_attr and gap_attr.HasAuthoredValue() else None
        ground = GroundInfo(found.grounds[0], z, mu, rest, gap if gap is None or math.isfinite(gap) else None)
    ignore = [] if include_ground else [f"^{re.escape(g)}(/.*)?$" for g in found.grounds]
    b = newton.ModelBuilder()
    try:
        res = b.add_usd(stage, enable_self_collisions=False, ignore_paths=ignore, verbose=verbose)
    except (ValueError, NotImplementedError) as e:
        raise SceneError(f"{name}: Newton cannot load it: {e}") from e
    paths = res["path_body_map"]
    _post_check(b, found, robot)
    _inherited_materials(stage, b, res["path_shape_map"])
    obj_body = paths.get(found.object_body) if found.object_body else None
    obj_name = None
    if found.object_body:
        op = stage.GetPrimAtPath(found.object_body)
        attr = op.GetAttribute(OBJECT_NAME_ATTR)
        obj_name = str(attr.Get()) if attr and attr.HasValue() else op.GetName()
    _fix_collisions(b, len(BODY_NAMES), obj_body)
    from dreamwarp.sim.world import world_layout

    hum, layout = world_layout(b, robot, found.humanoid_root, obj_body, obj_name, found.object_body or name)
    labels = tuple(b.body_label)
    names = tuple(BODY_NAMES) + tuple(obj_name if i == obj_body else labels[i].rsplit("/", 1)[-1]
                                      for i in range(len(BODY_NAMES), b.body_count))
    info = SceneInfo(
        source=name, humanoid_path=found.humanoid_root, humanoid_body_ids=tuple(range(len(BODY_NAMES))),
        object_path=found.object_body, object_name=obj_name, object_body=obj_body, body_paths=labels,
        body_names=names, obstacle_shapes=tuple(res["path_shape_map"][p] for p in found.obstacles if p in res["path_shape_map"]),
        ground=ground, humanoid=hum, layout=layout, shape_paths=dict(res["path_shape_map"]))
    return b, info
