# SPDX-License-Identifier: MIT
"""A humanoid as a UsdPhysics articulation, authored with usd-core from its
:class:`dreamwarp.assets.robot.RobotSpec` table (default: SMPL-X, :mod:`dreamwarp.assets.smplx`).

Layout under the humanoid prim (default ``/humanoid``)::

    /humanoid                 Xform, PhysicsArticulationRootAPI, NewtonArticulationRootAPI
                              (newton:selfCollisionEnabled = false: InterMimic col_filter, docs/task.md#humanoid)
    /humanoid/<Body>          Xform, PhysicsRigidBodyAPI, at its rest (T-pose) position, no rotation
    /humanoid/<Body>/collider Capsule / Sphere / Cube, PhysicsCollisionAPI, PhysicsMassAPI density
    /humanoid/joints/J<bb>_<Body>
                              PhysicsJoint (a D6): transX/Y/Z locked (limit low > high), rotX/Y/Z
                              limited to the table range (degrees), PhysicsDriveAPI:rotX/Y/Z with
                              stiffness/damping, NewtonJointAPI newton:armature

Joint prims are numbered in table order (``J01_L_Hip`` ...): the USD physics parser lists joints
by path, and Newton orders the tree depth-first by that list, so the numbering reproduces the
table's body, joint and DoF order. The D6 rotation axes compose as R = Rx Ry Rz, as the hinge chain
of omomo.xml (Newton adds D6 angular axes in x, y, z order).

Units (what Newton's importer does with them, newton/_src/usd/_joints.py): angular limits,
targets and drive gains are per degree (PhysX convention); Newton converts limits to radians and
divides stiffness/damping by pi/180. Gains are therefore authored as kp * pi/180, picking the
float32 value whose conversion gives back kp exactly (:func:`drive_gain_per_degree`).
The root has no joint: Newton gives a floating articulation a FREE base joint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from dreamwarp.assets.humanoid_newton import body_geoms, tpose_root_height
from dreamwarp.assets.robot import BodySpec, Geom, RobotSpec, default_robot

HUMANOID_PATH = "/humanoid"
JOINTS_SCOPE = "joints"
COLLIDER_NAME = "collider"
ROT_DOFS = ("rotX", "rotY", "rotZ")
TRANS_DOFS = ("transX", "transY", "transZ")
DEG2RAD = math.pi / 180.0  # Newton's importer: float(np.pi / 180)
DRIVE_MAX_FORCE = 1.0e6  # Newton's JointDofConfig default effort_limit (what add_humanoid gets); USD's is inf


def joint_prim_name(body_index: int, robot: RobotSpec | None = None) -> str:
    """Name of the joint prim of body ``body_index`` (>= 1): ``J01_L_Hip``; sorts in table order."""
    return f"J{body_index:02d}_{(robot or default_robot()).bodies[body_index].name}"


def drive_gain_per_degree(gain_per_rad: float) -> float:
    """The float32 per-degree gain g whose conversion g / (pi/180) comes closest to the per-radian gain.

    USD drive stiffness/damping are float32; Newton divides them by pi/180 (in float64) and the
    model stores float32. Among the float32 neighbours of gain * pi/180 the one that gives back
    float32(gain) exactly is taken when there is one (so for every gain of the table); otherwise the
    nearest (within one float32 step of the gain).
    """
    target = np.float32(gain_per_rad)
    g = np.float32(gain_per_rad * DEG2RAD)
    cands = [g]
    lo = hi = g
    for _ in range(4):
        lo = np.nextafter(lo, np.float32(-np.inf))
        hi = np.nextafter(hi, np.float32(np.inf))
        cands += [lo, hi]
    for c in cands:
        if np.float32(float(c) / DEG2RAD) == target:
            return float(c)
    return float(min(cands, key=lambda c: abs(float(c) / DEG2RAD - gain_per_rad)))


def _rest_positions(offsets: np.ndarray, parents: tuple[int, ...]) -> np.ndarray:
    """Body origins at the T-pose (no joint rotation), relative to the root, [B, 3]."""
    pos = np.zeros((len(parents), 3))
    for i in range(1, len(parents)):
        pos[i] = pos[parents[i]] + offsets[i]
    return pos


def _offsets_tensor(offsets, robot: RobotSpec) -> torch.Tensor:
    off = robot.generic_offsets(dtype=torch.float64) if offsets is None else torch.as_tensor(offsets).detach().to("cpu", torch.float64)
    if tuple(off.shape) != (robot.num_bodies, 3) or not torch.isfinite(off).all():
        raise ValueError(f"offsets must be finite [{robot.num_bodies}, 3] joint offsets, got shape {list(off.shape)}")
    return off


def standing_height(offsets=None, geoms: str = "follow", robot: RobotSpec | None = None) -> float:
    """Pelvis height (m) that puts the lowest geom of the T-pose on the floor (as add_humanoid)."""
    robot = robot or default_robot()
    off = _offsets_tensor(offsets, robot)
    return tpose_root_height(off, body_geoms(None if offsets is None else off, geoms, robot), robot.parents)


def _quat_z_to(d: np.ndarray) -> tuple[float, float, float, float]:
    """Shortest-arc rotation (w, x, y, z) taking +z onto the unit vector d."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -1.0 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    axis = np.cross(z, d)
    w = 1.0 + c
    q = np.array([w, *axis])
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def set_pose(xformable, translate: Sequence[float] | None = None, orient_wxyz=None, scale=None) -> None:
    """Author translate, orient (w, x, y, z) and scale ops (double precision), in that order."""
    from pxr import Gf, UsdGeom

    if translate is not None:
        xformable.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, translate)))
    if orient_wxyz is not None:
        w, x, y, z = orient_wxyz
        xformable.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(w, Gf.Vec3d(x, y, z)))
    if scale is not None:
        xformable.AddScaleOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, scale)))


def schema_attr(prim, name: str, type_name, value, *, uniform: bool = False):
    """Author a Newton schema attribute as the schema declares it (not ``custom``), so the written
    text is the same whether or not the newton-usd-schemas plugin is registered in this process."""
    from pxr import Sdf

    var = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
    attr = prim.CreateAttribute(name, type_name, False, var)
    attr.Set(value)
    return attr


def contact_offsets(prim, gap: float | None = None, margin: float = 0.0) -> None:
    """NewtonCollisionAPI on a collider: margin (0, as add_humanoid: docs/simulator.md#model) and, if given, the
    contact gap (detection distance beyond the surface, m; unset = the builder's rigid_gap)."""
    from pxr import Sdf

    prim.AddAppliedSchema("NewtonCollisionAPI")
    schema_attr(prim, "newton:contactMargin", Sdf.ValueTypeNames.Float, float(margin))
    if gap is not None:
        schema_attr(prim, "newton:contactGap", Sdf.ValueTypeNames.Float, float(gap))


def author_geom(stage, path: str, geom: Geom, density: float, gap: float | None = None):
    """One collision geom (body frame) as a UsdGeom gprim with CollisionAPI, MassAPI density and
    Newton contact offsets (:func:`contact_offsets`)."""
    from pxr import UsdGeom, UsdPhysics

    if geom.kind == "sphere":
        g = UsdGeom.Sphere.Define(stage, path)
        r = float(geom.size[0])
        g.CreateRadiusAttr(r)
        g.CreateExtentAttr([(-r, -r, -r), (r, r, r)])
        set_pose(g, translate=geom.a)
    elif geom.kind == "box":
        g = UsdGeom.Cube.Define(stage, path)
        g.CreateSizeAttr(1.0)
        g.CreateExtentAttr([(-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)])
        set_pose(g, translate=geom.a, scale=[2.0 * h for h in geom.size])
    elif geom.kind == "capsule":
        a, b = np.asarray(geom.a, dtype=np.float64), np.asarray(geom.b, dtype=np.float64)
        length = float(np.linalg.norm(b - a))
        if length <= 0.0:
            raise ValueError(f"{path}: capsule with coincident end points")
        r = float(geom.size[0])
        seg = b - a if b[2] >= a[2] else a - b  # symmetric: the direction nearer +z, as add_humanoid
        g = UsdGeom.Capsule.Define(stage, path)
        g.CreateAxisAttr(UsdGeom.Tokens.z)
        g.CreateRadiusAttr(r)
        g.CreateHeightAttr(length)
        g.CreateExtentAttr([(-r, -r, -length / 2 - r), (r, r, length / 2 + r)])
        set_pose(g, translate=(a + b) / 2.0, orient_wxyz=_quat_z_to(seg / length))
    else:
        raise ValueError(f"{path}: unsupported geom kind {geom.kind!r}")
    prim = g.GetPrim()
    UsdPhysics.CollisionAPI.Apply(prim)
    UsdPhysics.MassAPI.Apply(prim).CreateDensityAttr(float(density))
    contact_offsets(prim, gap)
    return prim


def _author_joint(stage, path: str, parent_path: str, child_path: str, offset: np.ndarray, spec: BodySpec, armature: float):
    from pxr import Gf, Sdf, UsdPhysics

    j = UsdPhysics.Joint.Define(stage, path)
    j.CreateBody0Rel().SetTargets([Sdf.Path(parent_path)])
    j.CreateBody1Rel().SetTargets([Sdf.Path(child_path)])
    j.CreateLocalPos0Attr(Gf.Vec3f(*map(float, offset)))
    j.CreateLocalRot0Attr(Gf.Quatf(1.0))
    j.CreateLocalPos1Attr(Gf.Vec3f(0.0))
    j.CreateLocalRot1Attr(Gf.Quatf(1.0))
    prim = j.GetPrim()
    for dof in TRANS_DOFS:  # locked: a limit whose low is above its high (UsdPhysics convention)
        lim = UsdPhysics.LimitAPI.Apply(prim, dof)
        lim.CreateLowAttr(1.0)
        lim.CreateHighAttr(-1.0)
    kp, kd = drive_gain_per_degree(spec.kp), drive_gain_per_degree(spec.kd)
    for axis, dof in enumerate(ROT_DOFS):
        lim = UsdPhysics.LimitAPI.Apply(prim, dof)
        lim.CreateLowAttr(float(spec.range_lo_deg[axis]))
        lim.CreateHighAttr(float(spec.range_hi_deg[axis]))
        drive = UsdPhysics.DriveAPI.Apply(prim, dof)
        drive.CreateTypeAttr(UsdPhysics.Tokens.force)
        drive.CreateStiffnessAttr(kp)
        drive.CreateDampingAttr(kd)
        drive.CreateTargetPositionAttr(0.0)
        drive.CreateMaxForceAttr(DRIVE_MAX_FORCE)
    prim.AddAppliedSchema("NewtonJointAPI")
    schema_attr(prim, "newton:armature", Sdf.ValueTypeNames.Float, float(armature))
    return prim


def author_humanoid(stage, path: str = HUMANOID_PATH, *, offsets=None, root_pos: Sequence[float] | None = None,
                    geoms: str = "follow", gap: float | None = None, robot: RobotSpec | None = None):
    """Author the humanoid articulation of ``robot`` (default: the default robot) under ``path`` on ``stage``;
    returns the root prim.

    offsets: joint offsets [B, 3] (m, parent frame; default the table's generic skeleton).
    root_pos: pelvis position in the parent prim's frame (default (0, 0, standing_height())).
    geoms: "follow" (capsules follow fitted bones) or "table", as :func:`add_humanoid`.
    gap: contact gap of every geom (m); None leaves it to the builder, as add_humanoid's default.
    The stage should be z-up with metersPerUnit = kilogramsPerUnit = 1 (:func:`new_stage`).
    """
    from pxr import Sdf, UsdGeom, UsdPhysics

    robot = robot or default_robot()
    off_t = _offsets_tensor(offsets, robot)
    gs = body_geoms(None if offsets is None else off_t, geoms, robot)
    off = off_t.numpy()
    rest = _rest_positions(off, robot.parents)
    if root_pos is None:
        root_pos = (0.0, 0.0, tpose_root_height(off_t, gs, robot.parents))
    root = UsdGeom.Xform.Define(stage, path)
    set_pose(root, translate=root_pos)
    rp = root.GetPrim()
    UsdPhysics.ArticulationRootAPI.Apply(rp)
    rp.AddAppliedSchema("NewtonArticulationRootAPI")
    schema_attr(rp, "newton:selfCollisionEnabled", Sdf.ValueTypeNames.Bool, False)
    body_paths = []
    for i, spec in enumerate(robot.bodies):
        bp = f"{path}/{spec.name}"
        body = UsdGeom.Xform.Define(stage, bp)
        set_pose(body, translate=rest[i])
        UsdPhysics.RigidBodyAPI.Apply(body.GetPrim())
        author_geom(stage, f"{bp}/{COLLIDER_NAME}", gs[i], spec.density, gap)
        body_paths.append(bp)
    UsdGeom.Scope.Define(stage, f"{path}/{JOINTS_SCOPE}")
    for i, spec in enumerate(robot.bodies):
        if spec.parent is None:
            continue
        _author_joint(stage, f"{path}/{JOINTS_SCOPE}/{joint_prim_name(i, robot)}", body_paths[robot.parents[i]], body_paths[i],
                      off[i], spec, robot.armature)
    return rp


def new_stage(path: str | None = None):
    """An empty z-up stage in metres and kilograms (in memory, or a new layer at ``path``)."""
    from pxr import Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.CreateInMemory() if path is None else Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    return stage


def humanoid_stage(offsets=None, geoms: str = "follow", robot: RobotSpec | None = None):
    """A stage holding only the humanoid (default prim ``/humanoid``), e.g. to be referenced."""
    stage = new_stage()
    prim = author_humanoid(stage, HUMANOID_PATH, offsets=offsets, geoms=geoms, robot=robot)
    stage.SetDefaultPrim(prim)
    return stage


__all__ = [
    "HUMANOID_PATH",
    "author_humanoid",
    "contact_offsets",
    "drive_gain_per_degree",
    "humanoid_stage",
    "joint_prim_name",
    "new_stage",
    "standing_height",
]
