# SPDX-License-Identifier: MIT
"""The world builder (one, from USD stages): layout, object mass from density, upright start pose, which stage
is used (the shipped scene, one authored for the settings, or the user's), and bad stages named."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

import newton
from dreamwarp.assets.objects import ObjectAsset, get_object
from dreamwarp.assets.smplx import generic_offsets, total_mass
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.scene_check import SceneError
from dreamwarp.sim.world import SCENES, Y_UP_TO_Z_UP, build_world, object_rest_pose

sys.path.insert(0, str(Path(__file__).parent))
from direct_world import direct_world  # noqa: E402


def test_layout_and_masses():
    box = get_object("box")
    b, info = build_world(SimConfig(), box)
    L = info.layout
    assert Path(info.source) == SCENES / "humanoid_box.usda"  # the shipped scene: generic skeleton, default settings
    assert (L.bodies, L.joints, L.coords, L.dofs, L.articulations) == (53, 53, 167, 165, 2)
    assert L.object_body == 52 and L.object_coord == 160 and L.object_dof == 159
    assert (L.hinge_coords, L.hinge_dofs) == (slice(7, 160), slice(6, 159))
    assert b.joint_type[52] == newton.JointType.FREE and b.joint_child[52] == 52
    assert sum(b.body_mass[:52]) == pytest.approx(total_mass(), rel=1e-6)
    assert b.body_mass[52] == pytest.approx(200.0 * 0.4 * 0.3 * 0.3, rel=1e-5)  # docs/task.md#objects: density 200
    b2, info2 = build_world(SimConfig(object_density=1000.0), box)
    assert not Path(str(info2.source)).is_file()  # not the shipped scene: authored in memory for this density
    assert b2.body_mass[52] == pytest.approx(1000.0 * 0.036, rel=1e-5)
    assert L.object_start_pos == pytest.approx((1.0, 0.0, 0.151))  # half height 0.15 + 1 mm
    # contact detection band = D.1 contact_offset 0.02 m, not Newton's 0.1 m default; no margins
    assert b.shape_gap == pytest.approx([0.02] * b.shape_count) and all(m == 0.0 for m in b.shape_margin)
    assert b.shape_material_mu[L.object_shapes[0]] == pytest.approx(0.6) and b.shape_material_mu[0] == pytest.approx(1.0)
    g = info.ground
    assert (g.height, g.friction, g.restitution, g.gap) == pytest.approx((0.0, 0.9, 0.7, 0.02))


def test_fitted_skeleton_is_authored_for_the_run():
    """A subject's bones: the stage is authored in memory with them, and loads as the direct Newton build."""
    off = generic_offsets() * torch.linspace(0.9, 1.1, 52)[:, None]
    b, info = build_world(SimConfig(), get_object("chair"), off)
    bd, _ = direct_world(SimConfig(), get_object("chair"), off)
    torch.testing.assert_close(info.layout.humanoid.offsets[1:], off[1:], atol=1e-6, rtol=0)
    np.testing.assert_allclose(np.asarray(b.joint_X_p, np.float64), np.asarray(bd.joint_X_p, np.float64), atol=1e-6)
    np.testing.assert_allclose(b.body_mass, bd.body_mass, rtol=1e-5)
    assert info.layout.humanoid.root_height == pytest.approx(bd.joint_q[2], abs=1e-6)


def test_y_up_mesh_object_is_stood_up_on_the_floor():
    mesh = trimesh.creation.box(extents=(0.2, 0.6, 0.3))  # tall along y, as the Y-up scans are
    obj = ObjectAsset("scan", mesh, np.zeros((1024, 3), np.float32), None, 200.0, "mesh")
    pos, quat = object_rest_pose(obj, 1.0)
    assert quat == Y_UP_TO_Z_UP and pos[2] == pytest.approx(0.301)
    b, info = build_world(SimConfig(), obj)
    L = info.layout
    assert [b.shape_type[s] for s in L.object_shapes] == [newton.GeoType.CONVEX_MESH]  # its hull, no visual copy
    assert b.shape_count == 53 and b.body_mass[L.object_body] == pytest.approx(200.0 * 0.2 * 0.6 * 0.3, rel=1e-4)


def test_a_users_stage_must_hold_the_tracked_object_and_a_ground(tmp_path):
    from pxr import Sdf, Usd

    chair = SCENES / "humanoid_chair.usda"
    with pytest.raises(SceneError, match="its object is 'chair', the run tracks 'box'"):
        build_world(SimConfig(scene=str(chair)), get_object("box"))
    stage = Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(chair)))
    stage.RemovePrim("/World/ground")
    bare = tmp_path / "no_ground.usda"
    stage.GetRootLayer().Export(str(bare))
    with pytest.raises(SceneError, match="no ground plane"):
        build_world(SimConfig(scene=str(bare)), get_object("chair"))
    _, info = build_world(SimConfig(scene=str(chair)), get_object("chair"), generic_offsets() * 1.1)  # its own skeleton
    torch.testing.assert_close(info.layout.humanoid.offsets, generic_offsets(), atol=1e-6, rtol=0)
