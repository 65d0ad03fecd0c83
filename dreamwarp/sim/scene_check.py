# SPDX-License-Identifier: MIT
"""Validation of USD stages before they load into Newton (docs/simulator.md#usd-scenes).

:func:`check_stage` finds the humanoid articulation (all bodies of its RobotSpec: 52 for SMPL-X), the object and the
static obstacles of a stage, and raises :class:`SceneError` naming the prim and the problem for: no
humanoid articulation, a dynamic body without a collider, missing mass (no MassAPI mass or
density and no density from a physics material), an unsupported joint type or a joint that does not
free the three rotations of a humanoid hinge triple. :mod:`dreamwarp.sim.scene_usd` authors and
loads the stages.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dreamwarp.assets.robot import RobotSpec

log = logging.getLogger(__name__)


class SceneError(ValueError):
    """A stage that cannot be a dreamwarp world; the message names the prim and the problem."""


SUPPORTED_JOINTS = ("PhysicsJoint", "PhysicsFixedJoint", "PhysicsRevoluteJoint", "PhysicsPrismaticJoint", "PhysicsSphericalJoint")
HUMANOID_JOINTS = ("PhysicsJoint", "PhysicsRevoluteJoint")  # a D6, or three stacked hinges Newton merges into one


@dataclass
class _Found:
    """What the checks found on the stage (prim paths)."""

    humanoid_root: str
    humanoid_bodies: dict[str, str]  # robot body name -> body prim path
    object_body: str | None
    grounds: list[str]
    obstacles: list[str]


def open_stage(source):
    """(stage, name) from a path or an open Usd.Stage; SceneError if it cannot be read or composed."""
    from pxr import Tf, Usd

    if isinstance(source, (str, Path)):
        p = Path(source)
        if not p.is_file():
            raise SceneError(f"{p}: no such USD file")
        try:
            stage = Usd.Stage.Open(str(p))
        except Tf.ErrorException as e:
            raise SceneError(f"{p}: USD cannot read it: {str(e).strip()}") from None
        if stage is None:
            raise SceneError(f"{p}: USD cannot read it")
        name = str(p)
    elif isinstance(source, Usd.Stage):
        stage, name = source, source.GetRootLayer().identifier
    else:
        raise TypeError(f"expected a path or a Usd.Stage, got {type(source).__name__}")
    errors = stage.GetCompositionErrors()
    if errors:
        raise SceneError(f"{name}: composition errors: " + "; ".join(e.GetMessage() for e in errors))
    return stage, name


def _prims(stage):
    from pxr import Usd

    return list(Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies()))


def _owner_body(prim):
    from pxr import UsdPhysics

    while prim and prim.IsValid() and not prim.IsPseudoRoot():
        if prim.HasAPI(UsdPhysics.RigidBodyAPI):
            return prim
        prim = prim.GetParent()
    return None


def _has_mass(prim) -> bool:
    from pxr import UsdPhysics

    if not prim.HasAPI(UsdPhysics.MassAPI):
        return False
    api = UsdPhysics.MassAPI(prim)
    return any((a.Get() or 0.0) > 0.0 and math.isfinite(a.Get()) for a in (api.GetMassAttr(), api.GetDensityAttr()))


def _physics_material(prim, inherited: bool):
    """The physics material bound to ``prim`` (its own binding, or also an ancestor's), or None."""
    from pxr import UsdPhysics, UsdShade

    api = UsdShade.MaterialBindingAPI(prim)
    if inherited:
        mat, _ = api.ComputeBoundMaterial("physics")
    else:
        mat = api.GetDirectBinding("physics").GetMaterial()
    if not mat or not mat.GetPrim().HasAPI(UsdPhysics.MaterialAPI):
        return None
    return UsdPhysics.MaterialAPI(mat.GetPrim())


def _material_density(prim) -> float:
    """Density of the collider's own physics material (Newton ignores inherited bindings for mass)."""
    mat = _physics_material(prim, inherited=False)
    return float(mat.GetDensityAttr().Get() or 0.0) if mat else 0.0


def _inherited_materials(stage, b, shape_paths: dict[str, int]) -> None:
    """Friction and restitution of a material bound on an ancestor (Newton reads only a collider's
    own binding): applied to the shapes that have no binding of their own."""
    for path, s in shape_paths.items():
        prim = stage.GetPrimAtPath(path)
        if not prim or _physics_material(prim, inherited=False) is not None:
            continue
        mat = _physics_material(prim, inherited=True)
        if mat is not None:
            b.shape_material_mu[s] = float(mat.GetDynamicFrictionAttr().Get())
            b.shape_material_restitution[s] = float(mat.GetRestitutionAttr().Get())


def _free_axes(joint) -> dict[str, bool]:
    """Per D6 axis: free (a limit with low < high) or not (locked limit, or none: Newton locks it)."""
    from pxr import UsdPhysics

    out = {}
    for dof in ("transX", "transY", "transZ", "rotX", "rotY", "rotZ"):
        lim = UsdPhysics.LimitAPI.Get(joint, dof)
        if lim and joint.HasAPI(UsdPhysics.LimitAPI, dof):
            lo, hi = lim.GetLowAttr().Get(), lim.GetHighAttr().Get()
            out[dof] = lo is None or hi is None or lo < hi
        else:
            out[dof] = False
    return out


def _find_humanoid(stage, name: str, bodies: list, robot: RobotSpec) -> tuple[str, dict[str, str]]:
    from pxr import UsdPhysics

    BODY_NAMES = robot.body_names  # noqa: N806

    roots = [p for p in _prims(stage) if p.HasAPI(UsdPhysics.ArticulationRootAPI)]
    best: tuple[int, str, dict] | None = None
    for root in roots:
        scope = str((root.GetParent() if root.HasAPI(UsdPhysics.RigidBodyAPI) else root).GetPath())
        found = {b.GetName(): str(b.GetPath()) for b in bodies
                 if b.GetName() in BODY_NAMES and (str(b.GetPath()) + "/").startswith(scope.rstrip("/") + "/")}
        if best is None or len(found) > best[0]:
            best = (len(found), str(root.GetPath()), found)
    if best is None or best[0] == 0:
        named = [str(b.GetPath()) for b in bodies if b.GetName() == BODY_NAMES[0]]
        hint = f" (bodies such as {named[0]} exist, but no prim above them has it)" if named else ""
        raise SceneError(f"{name}: no humanoid articulation: no prim with PhysicsArticulationRootAPI holds the "
                         f"{robot.name} rigid bodies ({', '.join(BODY_NAMES[:2])}, ...){hint}")
    n, root, found = best
    missing = [b for b in BODY_NAMES if b not in found]
    if missing:
        raise SceneError(f"{root}: not a complete humanoid articulation: {len(missing)} of its {len(BODY_NAMES)} "
                         f"{robot.name} rigid bodies are missing ({', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''})")
    return root, found


def check_stage(stage, name: str = "stage", robot: RobotSpec | None = None) -> _Found:
    """Check a stage before Newton loads it for a humanoid ``robot`` (default: the default robot); raises
    SceneError naming the first offending prim."""
    from pxr import UsdGeom, UsdPhysics

    from dreamwarp.assets.robot import default_robot

    robot = robot or default_robot()

    prims = _prims(stage)
    if not any(p.IsA(UsdPhysics.Scene) for p in prims):
        log.warning("%s: no PhysicsScene prim: gravity will be Newton's default (-9.81 m/s^2 along -z)", name)
    bodies = [p for p in prims if p.HasAPI(UsdPhysics.RigidBodyAPI)]
    colliders: dict[str, list] = {}
    grounds, obstacles = [], []
    for p in prims:
        if not p.HasAPI(UsdPhysics.CollisionAPI) or not UsdPhysics.CollisionAPI(p).GetCollisionEnabledAttr().Get():
            continue
        owner = _owner_body(p)
        if owner is None:
            (grounds if p.IsA(UsdGeom.Plane) else obstacles).append(str(p.GetPath()))
        else:
            colliders.setdefault(str(owner.GetPath()), []).append(p)
    root, hum = _find_humanoid(stage, name, bodies, robot)
    hum_paths = set(hum.values())
    dynamic_others = []
    for b in bodies:
        api = UsdPhysics.RigidBodyAPI(b)
        path = str(b.GetPath())
        if not api.GetRigidBodyEnabledAttr().Get() or api.GetKinematicEnabledAttr().Get():
            continue
        if path not in colliders:
            raise SceneError(f"{path}: dynamic rigid body without a collision shape (give it a collider with "
                             "PhysicsCollisionAPI, or make it kinematic or static)")
        if not _has_mass(b):
            for c in colliders[path]:
                if not _has_mass(c) and _material_density(c) <= 0.0:
                    raise SceneError(f"{c.GetPath()}: missing mass: neither this collider nor its body {path} has "
                                     "PhysicsMassAPI mass or density, nor a bound physics material with a density")
        if path not in hum_paths:
            dynamic_others.append(path)
    if len(dynamic_others) > 1:
        raise SceneError(f"{dynamic_others[1]}: a second dynamic body besides the object {dynamic_others[0]}; a "
                         "world holds the humanoid and one object (make the others static: no PhysicsRigidBodyAPI)")
    parent_of = {s.name: s.parent for s in robot.bodies}
    name_of = {v: k for k, v in hum.items()}
    jointed = set()
    for j in (p for p in prims if p.IsA(UsdPhysics.Joint)):
        jp, typ = str(j.GetPath()), j.GetTypeName()
        joint = UsdPhysics.Joint(j)
        if not joint.GetJointEnabledAttr().Get():
            continue
        if typ not in SUPPORTED_JOINTS:
            raise SceneError(f"{jp}: unsupported joint type {typ} (supported: {', '.join(SUPPORTED_JOINTS)})")
        b0 = [str(t) for t in joint.GetBody0Rel().GetTargets()]
        b1 = [str(t) for t in joint.GetBody1Rel().GetTargets()]
        child = name_of.get(b1[0]) if b1 else None
        parent = name_of.get(b0[0]) if b0 else None
        if child is None or parent is None:
            raise SceneError(f"{jp}: unsupported joint: only the humanoid's own joints are allowed (it connects "
                             f"{b0 or 'the world'} to {b1 or 'the world'}; the object must be a free body)")
        if parent_of[child] != parent:
            raise SceneError(f"{jp}: unsupported joint: it hangs {child} from {parent}; the {robot.name} tree hangs it "
                             f"from {parent_of[child]} (body0 = parent, body1 = child)")
        if typ not in HUMANOID_JOINTS:
            raise SceneError(f"{jp}: unsupported joint type {typ} for the humanoid: it needs a D6 PhysicsJoint "
                             "(rotX, rotY, rotZ free, translations locked) or three PhysicsRevoluteJoints")
        if typ == "PhysicsJoint":
            free = _free_axes(j)
            bad = [a for a in ("transX", "transY", "transZ") if free[a]] + [a for a in ("rotX", "rotY", "rotZ") if not free[a]]
            if bad:
                raise SceneError(f"{jp}: unsupported joint for the humanoid: axes {', '.join(bad)} are wrong (needs "
                                 "rotX, rotY, rotZ limited with low < high and transX/Y/Z locked with low > high)")
        jointed.add(child)
    unjointed = [n for n in hum if parent_of[n] is not None and n not in jointed]
    if unjointed:
        raise SceneError(f"{hum[unjointed[0]]}: no joint to its parent {parent_of[unjointed[0]]} "
                         f"({len(unjointed)} humanoid bodies have none)")
    return _Found(root, hum, dynamic_others[0] if dynamic_others else None, grounds, obstacles)


# ---------------------------------------------------------------- loading
