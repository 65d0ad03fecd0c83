# SPDX-License-Identifier: MIT
"""An independent reference for the USD world builder: one world built directly in Newton code (the humanoid
by :func:`dreamwarp.assets.humanoid_newton.add_humanoid` from the table, the object by ``add_body`` and its
boxes or convex hulls), the way dreamwarp built its worlds before the simulator took them from USD stages.
Tests compare the loaded stages with it; the library has one builder (dreamwarp.sim.world)."""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

import newton
from dreamwarp.assets.humanoid_newton import add_humanoid
from dreamwarp.assets.objects import ObjectAsset
from dreamwarp.assets.robot import RobotSpec
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.world import OBJECT_GROUP, WorldLayout, object_rest_pose


def direct_world(cfg: SimConfig, obj: ObjectAsset, offsets: torch.Tensor | None = None,
                 robot: RobotSpec | None = None) -> tuple[newton.ModelBuilder, WorldLayout]:
    """(builder, layout) of one humanoid + object world, built in code."""
    b = newton.ModelBuilder(gravity=(0.0, 0.0, cfg.gravity))
    info = add_humanoid(b, offsets, label="humanoid", friction=cfg.humanoid_friction, gap=cfg.contact_gap, robot=robot)
    density = cfg.object_density if cfg.object_density is not None else obj.density
    pos, quat = object_rest_pose(obj, cfg.object_start_x)
    body = b.add_body(xform=wp.transform(pos, wp.quat(*quat)), label=f"object/{obj.name}")
    shape_cfg = newton.ModelBuilder.ShapeConfig(density=density, mu=cfg.object_friction, restitution=cfg.object_restitution,
                                                margin=0.0, gap=cfg.contact_gap, collision_group=OBJECT_GROUP)
    shapes = []
    if obj.primitives is not None:
        for i, p in enumerate(obj.primitives):
            hx, hy, hz = p.half_extents
            xf = wp.transform(tuple(p.center), wp.quat(*p.quat_xyzw))
            shapes.append(b.add_shape_box(body, xform=xf, hx=hx, hy=hy, hz=hz, cfg=shape_cfg, label=f"object/{obj.name}/box{i}"))
    else:
        for i, hull in enumerate(obj.collision_hulls()):
            mesh = newton.Mesh(np.asarray(hull.vertices, dtype=np.float32), np.asarray(hull.faces, dtype=np.int32).ravel(),
                               maxhullvert=cfg.object_max_hull_vertices)
            shapes.append(b.add_shape_convex_hull(body, mesh=mesh, cfg=shape_cfg, label=f"object/{obj.name}/hull{i}"))
    layout = WorldLayout(humanoid=info, object_name=obj.name, object_body=body, object_shapes=tuple(shapes),
                         bodies=b.body_count, joints=b.joint_count, coords=b.joint_coord_count, dofs=b.joint_dof_count,
                         shapes=b.shape_count, articulations=b.articulation_count, object_start_pos=pos, object_start_quat=quat)
    layout.check("direct_world")
    return b, layout
