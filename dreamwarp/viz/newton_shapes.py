# SPDX-License-Identifier: MIT
"""A robot's body shapes as Newton has them, for drawing in Rerun (a robot built from its asset: the G1).

The spec rows of a robot imported from a URDF or MJCF (:class:`~dreamwarp.assets.g1.UrdfRobotSpec`, ``robot.urdf``
set) carry only a drawing sphere (``SPEC_SPHERE_RADIUS``, 2 cm); its geometry is what Newton builds from the asset:
the G1's collision hulls (at most 64 vertices each, :mod:`dreamwarp.sim.urdf_world`), boxes and cylinders, the
hand-less G1's MJCF primitives. :func:`newton_body_shapes` reads the shapes of a robot's bodies from a
``newton.ModelBuilder`` or a finalized ``newton.Model`` (``shape_body``, ``shape_type``, ``shape_transform``,
``shape_scale``, ``shape_source``; visible shapes only, sites left out) and merges each body's into one triangle
mesh in the body frame (a ``mesh`` :class:`~dreamwarp.viz.rerun_log.BodyShape`): primitives are tessellated with
trimesh (:data:`TESSELLATION`), meshes and convex hulls keep their vertices (times the shape's scale). A body
without shapes (the G1's pelvis, IMU and camera mounts, finger tips) keeps its spec row's geom, so every body is
drawn and takes its contact colour.

:func:`asset_body_shapes` builds the robot alone into a fresh builder, as the simulator does
(:func:`dreamwarp.sim.urdf_world.add_urdf_robot`: ~1 s for the G1 once its hulls are cached), and reads those.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import trimesh

from dreamwarp.assets.robot import RobotSpec

TESSELLATION = {"sphere_subdivisions": 2, "capsule_count": (12, 12), "cylinder_sections": 16}  # triangles of primitives

# newton.GeoType values (newton 1.x; checked against the enum in _geo_types)
_SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH, _CONVEX_MESH = 3, 4, 5, 6, 7, 8, 10
_VISIBLE, _SITE = 1, 8  # newton.ShapeFlags


@functools.cache
def _geo_types() -> None:
    """Fail loudly if Newton renumbered its shape types or flags."""
    import newton

    g, f = newton.GeoType, newton.ShapeFlags
    want = {g.SPHERE: _SPHERE, g.CAPSULE: _CAPSULE, g.ELLIPSOID: _ELLIPSOID, g.CYLINDER: _CYLINDER, g.BOX: _BOX,
            g.MESH: _MESH, g.CONVEX_MESH: _CONVEX_MESH, f.VISIBLE: _VISIBLE, f.SITE: _SITE}
    wrong = [f"{k.name} = {int(k)} (expected {v})" for k, v in want.items() if int(k) != v]
    if wrong:
        raise RuntimeError(f"newton's shape enums changed: {', '.join(wrong)}; update dreamwarp/viz/newton_shapes.py")


def _rows(x: Any) -> np.ndarray:
    """A builder list (of warp vectors / transforms / ints) or a model's warp array -> numpy [S, ...]."""
    if hasattr(x, "numpy"):
        return np.asarray(x.numpy())
    return np.asarray([list(v) if hasattr(v, "__len__") else v for v in x])


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """xyzw quaternion [4] -> rotation matrix [3, 3]."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def shape_mesh(kind: int, scale: np.ndarray, source: Any, where: str) -> trimesh.Trimesh:
    """One Newton shape in its own frame as a triangle mesh (Newton's conventions: capsules and cylinders along +z,
    ``scale`` = (radius, half height) for them, half extents for boxes, semi-axes for ellipsoids, a mesh's scale)."""
    t = TESSELLATION
    if kind == _SPHERE:
        return trimesh.creation.icosphere(subdivisions=t["sphere_subdivisions"], radius=float(scale[0]))
    if kind == _ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=t["sphere_subdivisions"], radius=1.0)
        m.vertices = m.vertices * np.asarray(scale[:3], dtype=np.float64)
        return m
    if kind == _CAPSULE:
        return trimesh.creation.capsule(height=2.0 * float(scale[1]), radius=float(scale[0]), count=list(t["capsule_count"]))
    if kind == _CYLINDER:
        return trimesh.creation.cylinder(radius=float(scale[0]), height=2.0 * float(scale[1]), sections=t["cylinder_sections"])
    if kind == _BOX:
        return trimesh.creation.box(extents=2.0 * np.asarray(scale[:3], dtype=np.float64))
    if kind in (_MESH, _CONVEX_MESH):
        if source is None or getattr(source, "vertices", None) is None:
            raise ValueError(f"{where}: a mesh shape without its mesh (shape_source)")
        v = np.asarray(source.vertices, dtype=np.float64) * np.asarray(scale[:3], dtype=np.float64)
        return trimesh.Trimesh(v, np.asarray(source.indices, dtype=np.int64).reshape(-1, 3), process=False)
    raise ValueError(f"{where}: Newton shape type {kind} cannot be drawn (sphere, ellipsoid, capsule, cylinder, box, mesh)")


def newton_body_meshes(source: Any, robot: RobotSpec, body_offset: int = 0) -> list[trimesh.Trimesh | None]:
    """Each robot body's visible Newton shapes merged into one mesh in the body frame (None: the body has none).

    source: a ``newton.ModelBuilder`` or ``newton.Model``; the robot's bodies are ``body_offset + b`` there (world w
    of the simulator's model: ``w * layout.bodies``)."""
    _geo_types()
    body, kind = _rows(source.shape_body).astype(np.int64), _rows(source.shape_type).astype(np.int64)
    xf, scale, flags = _rows(source.shape_transform), _rows(source.shape_scale), _rows(source.shape_flags).astype(np.int64)
    sources = list(source.shape_source)
    parts: list[list[trimesh.Trimesh]] = [[] for _ in range(robot.num_bodies)]
    for s in range(len(body)):
        b = int(body[s]) - body_offset
        if not 0 <= b < robot.num_bodies or not flags[s] & _VISIBLE or flags[s] & _SITE:
            continue
        m = shape_mesh(int(kind[s]), scale[s], sources[s], f"robot {robot.name} body {robot.body_names[b]} shape {s}")
        tf = np.eye(4)
        tf[:3, :3], tf[:3, 3] = quat_matrix(xf[s, 3:7]), xf[s, :3]
        parts[b].append(m.apply_transform(tf))
    return [None if not p else p[0] if len(p) == 1 else trimesh.util.concatenate(p) for p in parts]


def newton_body_shapes(source: Any, robot: RobotSpec, body_offset: int = 0) -> tuple:
    """The robot's bodies as :class:`~dreamwarp.viz.rerun_log.BodyShape` s in body order: ``mesh`` shapes from
    :func:`newton_body_meshes`, the spec row's geom for a body without Newton shapes."""
    from dreamwarp.viz.rerun_log import BodyShape, spec_body_shape

    out = []
    for spec, m in zip(robot.bodies, newton_body_meshes(source, robot, body_offset)):
        if m is None:
            out.append(spec_body_shape(spec))
        else:
            out.append(BodyShape(spec.name, "mesh", (0.0, 0.0, 0.0), vertices=np.float32(m.vertices),
                                 faces=np.uint32(m.faces)))
    return tuple(out)


def asset_body_shapes(robot: RobotSpec) -> tuple:
    """:func:`newton_body_shapes` of ``robot`` (``robot.urdf`` set) built alone from its asset into a fresh builder."""
    import newton

    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.urdf_world import add_urdf_robot

    b = newton.ModelBuilder()
    add_urdf_robot(b, robot, SimConfig())  # the simulator's build of the robot (SimConfig only sets contact materials)
    return newton_body_shapes(b, robot)
