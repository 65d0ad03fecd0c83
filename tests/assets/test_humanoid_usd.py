# SPDX-License-Identifier: MIT
"""The humanoid as a USD asset: what the stage says (pxr only), and that Newton's add_usd turns it
into the same builder as the direct path (add_humanoid)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dreamwarp.assets.humanoid_usd import (
    DEG2RAD,
    drive_gain_per_degree,
    humanoid_stage,
    joint_prim_name,
    standing_height,
)
from dreamwarp.assets.smplx import BODY_NAMES, PARENTS, SMPLX_BODIES, generic_offsets


@pytest.fixture(scope="module")
def stage():
    return humanoid_stage()


def test_gains_round_trip_exactly():
    for b in SMPLX_BODIES[1:]:
        for gain in (b.kp, b.kd):
            g = drive_gain_per_degree(gain)
            assert np.float32(g) == g  # representable as the USD float attribute
            assert np.float32(g / DEG2RAD) == np.float32(gain)  # what Newton's importer computes
    for gain in (123.456, 7.77, 2500.0):  # not every gain has an exact float32 per-degree twin
        assert drive_gain_per_degree(gain) / DEG2RAD == pytest.approx(gain, rel=1.2e-7)


def test_stage_structure(stage):
    from pxr import UsdGeom, UsdPhysics

    root = stage.GetPrimAtPath("/humanoid")
    assert stage.GetDefaultPrim() == root and UsdGeom.GetStageUpAxis(stage) == "Z"
    assert root.HasAPI(UsdPhysics.ArticulationRootAPI)
    assert root.GetAttribute("newton:selfCollisionEnabled").Get() is False
    bodies = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)]
    assert [p.GetName() for p in bodies] == list(BODY_NAMES)
    joints = sorted(str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdPhysics.Joint))
    assert joints == [f"/humanoid/joints/{joint_prim_name(i)}" for i in range(1, 52)]  # path order = table order
    for i in range(1, 52):
        spec = SMPLX_BODIES[i]
        j = stage.GetPrimAtPath(f"/humanoid/joints/{joint_prim_name(i)}")
        assert j.GetTypeName() == "PhysicsJoint"
        joint = UsdPhysics.Joint(j)
        assert joint.GetBody0Rel().GetTargets()[0].name == BODY_NAMES[PARENTS[i]]
        assert joint.GetBody1Rel().GetTargets()[0].name == spec.name
        np.testing.assert_allclose(joint.GetLocalPos0Attr().Get(), spec.offset, atol=1e-7)
        for k, dof in enumerate(("rotX", "rotY", "rotZ")):
            lim = UsdPhysics.LimitAPI(j, dof)
            assert (lim.GetLowAttr().Get(), lim.GetHighAttr().Get()) == (spec.range_lo_deg[k], spec.range_hi_deg[k])
            drive = UsdPhysics.DriveAPI(j, dof)
            assert math.isclose(drive.GetStiffnessAttr().Get(), spec.kp * DEG2RAD, rel_tol=1e-6)
            assert math.isclose(drive.GetDampingAttr().Get(), spec.kd * DEG2RAD, rel_tol=1e-6)
        for dof in ("transX", "transY", "transZ"):
            lim = UsdPhysics.LimitAPI(j, dof)
            assert lim.GetLowAttr().Get() > lim.GetHighAttr().Get()  # locked
        assert math.isclose(j.GetAttribute("newton:armature").Get(), 0.02, rel_tol=1e-6)


def test_geoms_match_the_table(stage):
    """Capsule end points, radii, box extents and densities recovered from the authored prims."""
    from pxr import Gf, UsdGeom, UsdPhysics

    cache = UsdGeom.XformCache()
    for spec in SMPLX_BODIES:
        body = stage.GetPrimAtPath(f"/humanoid/{spec.name}")
        geom = stage.GetPrimAtPath(f"/humanoid/{spec.name}/collider")
        assert geom.HasAPI(UsdPhysics.CollisionAPI)
        assert UsdPhysics.MassAPI(geom).GetDensityAttr().Get() == pytest.approx(spec.density, rel=1e-6)
        rel, _ = cache.ComputeRelativeTransform(geom, body)  # geom -> body frame
        g = spec.geom
        if g.kind == "capsule":
            cap = UsdGeom.Capsule(geom)
            h, r = cap.GetHeightAttr().Get(), cap.GetRadiusAttr().Get()
            ends = [np.array(rel.Transform(Gf.Vec3d(0, 0, s * h / 2))) for s in (-1, 1)]
            want = [np.array(g.a), np.array(g.b)]
            if np.linalg.norm(ends[0] - want[0]) > 1e-6:
                ends.reverse()
            np.testing.assert_allclose(ends, want, atol=1e-7)
            assert r == pytest.approx(g.size[0])
        elif g.kind == "sphere":
            assert UsdGeom.Sphere(geom).GetRadiusAttr().Get() == pytest.approx(g.size[0])
            np.testing.assert_allclose(rel.ExtractTranslation(), g.a, atol=1e-9)
        else:
            size = UsdGeom.Cube(geom).GetSizeAttr().Get()
            half = [size / 2 * rel.GetRow(k).GetLength() for k in range(3)]
            np.testing.assert_allclose(half, g.size, atol=1e-9)
            np.testing.assert_allclose(rel.ExtractTranslation(), g.a, atol=1e-9)


def test_standing_height_puts_the_feet_on_the_floor(stage):
    from pxr import UsdGeom

    z = standing_height()
    assert 0.9 < z < 0.97  # docs/sources.md#data-and-humanoid: 0.936 for the MJCF's geoms
    root = UsdGeom.Xformable(stage.GetPrimAtPath("/humanoid"))
    assert root.GetLocalTransformation().ExtractTranslation()[2] == pytest.approx(z)
    bbox = UsdGeom.BBoxCache(0, ["default"]).ComputeWorldBound(stage.GetPrimAtPath("/humanoid"))
    assert bbox.ComputeAlignedRange().GetMin()[2] == pytest.approx(0.0, abs=1e-6)


def test_bad_offsets_are_rejected():
    with pytest.raises(ValueError, match="offsets"):
        humanoid_stage(offsets=torch.zeros(51, 3))
    bad = generic_offsets()
    bad[3, 0] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        humanoid_stage(offsets=bad)


# ---------------------------------------------------------------- through Newton

def _load(stage):
    import newton
    import newton_usd_schemas  # noqa: F401  (a pinned dependency: Newton's add_usd needs its schemas)

    b = newton.ModelBuilder()
    b.add_usd(stage, enable_self_collisions=False)
    return b


def _direct(offsets=None):
    import newton

    from dreamwarp.assets.humanoid_newton import add_humanoid

    b = newton.ModelBuilder()
    add_humanoid(b, offsets)
    return b


_F32_FIELDS = ("joint_target_ke", "joint_target_kd", "joint_limit_lower", "joint_limit_upper", "joint_armature",
               "joint_stiffness", "joint_damping", "joint_effort_limit", "joint_velocity_limit", "joint_friction",
               "joint_limit_ke", "joint_limit_kd", "joint_axis", "joint_q")
_EXACT_FIELDS = ("joint_type", "joint_parent", "joint_child", "joint_dof_dim", "joint_q_start", "joint_qd_start",
                 "joint_target_mode")


def _compare(bu, bd):
    assert (bu.body_count, bu.joint_count, bu.joint_dof_count, bu.joint_coord_count) == (52, 52, 159, 160)
    assert [s.rsplit("/", 1)[-1] for s in bu.body_label] == list(BODY_NAMES)
    for f in _EXACT_FIELDS:
        assert list(getattr(bu, f)) == list(getattr(bd, f)), f
    for f in _F32_FIELDS:  # the model holds float32: these must be equal there
        a = np.asarray(getattr(bu, f), dtype=np.float32)
        c = np.asarray(getattr(bd, f), dtype=np.float32)
        np.testing.assert_allclose(a, c, rtol=1e-6, atol=1e-7, err_msg=f)
    for f in ("joint_target_ke", "joint_target_kd"):
        assert np.array_equal(np.float32(getattr(bu, f)), np.float32(getattr(bd, f))), f
    np.testing.assert_allclose(np.asarray(bu.joint_X_p, np.float64), np.asarray(bd.joint_X_p, np.float64), atol=1e-6)
    np.testing.assert_allclose(np.asarray(bu.joint_X_c, np.float64), np.asarray(bd.joint_X_c, np.float64), atol=1e-7)
    np.testing.assert_allclose(bu.body_mass, bd.body_mass, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(bu.body_inertia, np.float64), np.asarray(bd.body_inertia, np.float64),
                               rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(np.asarray(bu.body_com, np.float64), np.asarray(bd.body_com, np.float64), atol=1e-6)
    np.testing.assert_allclose(np.asarray(bu.body_q, np.float64), np.asarray(bd.body_q, np.float64), atol=1e-6)
    assert not any(bu.joint_stiffness) and not any(bu.joint_damping)  # no passive springs


def test_add_usd_gives_the_direct_model(stage):
    bu = _load(stage)
    _compare(bu, _direct())


def test_fitted_offsets_give_the_direct_model():
    off = generic_offsets(dtype=torch.float64) * 1.07
    off[1:, 1] += 0.004
    bu = _load(humanoid_stage(offsets=off))
    bd = _direct(off)
    _compare(bu, bd)
    assert bu.joint_q[2] == pytest.approx(bd.joint_q[2], abs=1e-6)
