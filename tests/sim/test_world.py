# SPDX-License-Identifier: MIT
"""One world's builder: humanoid + object layout, object mass from density, upright start pose."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import newton
from dreamwarp.assets.objects import ObjectAsset, get_object
from dreamwarp.assets.smplx import total_mass
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.world import Y_UP_TO_Z_UP, build_world, object_rest_pose


def test_layout_and_masses():
    box = get_object("box")
    b, L = build_world(SimConfig(), box)
    assert (L.bodies, L.joints, L.coords, L.dofs, L.articulations) == (53, 53, 167, 165, 2)
    assert L.object_body == 52 and L.object_coord == 160 and L.object_dof == 159
    assert (L.hinge_coords, L.hinge_dofs) == (slice(7, 160), slice(6, 159))
    assert b.joint_type[52] == newton.JointType.FREE and b.joint_child[52] == 52
    assert sum(b.body_mass[:52]) == pytest.approx(total_mass(), rel=1e-6)
    assert b.body_mass[52] == pytest.approx(200.0 * 0.4 * 0.3 * 0.3, rel=1e-5)  # REFERENCE.md C: density 200
    b2, _ = build_world(SimConfig(object_density=1000.0), box)
    assert b2.body_mass[52] == pytest.approx(1000.0 * 0.036, rel=1e-5)
    assert L.object_start_pos == pytest.approx((1.0, 0.0, 0.151))  # half height 0.15 + 1 mm
    # contact detection band = D.1 contact_offset 0.02 m, not Newton's 0.1 m default; no margins
    assert b.shape_gap == pytest.approx([0.02] * b.shape_count) and all(m == 0.0 for m in b.shape_margin)
    assert b.shape_material_mu[L.object_shapes[0]] == pytest.approx(0.6) and b.shape_material_mu[0] == pytest.approx(1.0)


def test_y_up_mesh_object_is_stood_up_on_the_floor():
    mesh = trimesh.creation.box(extents=(0.2, 0.6, 0.3))  # tall along y, as the Y-up scans are
    obj = ObjectAsset("scan", mesh, np.zeros((1024, 3), np.float32), None, 200.0, "mesh")
    pos, quat = object_rest_pose(obj, 1.0)
    assert quat == Y_UP_TO_Z_UP and pos[2] == pytest.approx(0.301)
    b, L = build_world(SimConfig(), obj)
    assert b.shape_type[L.object_shapes[0]] == newton.GeoType.CONVEX_MESH
    assert b.body_mass[L.object_body] == pytest.approx(200.0 * 0.2 * 0.6 * 0.3, rel=1e-4)
