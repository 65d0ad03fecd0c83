# SPDX-License-Identifier: MIT
"""USD scenes: the committed scenes are current, load into the same model as a world built directly in
Newton code (tests/sim/direct_world.py, the independent reference), hand-authored variants load, malformed
stages fail naming the prim, and a 2-world replicate stands under SolverMuJoCo."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

import newton
from dreamwarp.assets.convex_decomposition import CoacdParams, convex_decomposition
from dreamwarp.assets.objects import ObjectAsset, get_object, surface_points
from dreamwarp.assets.smplx import BODY_NAMES
from dreamwarp.commands.scene import DEFAULT_SCENES, write_default_scene
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.scene_usd import SceneError, author_scene, check_stage, load_scene, open_stage
sys.path.insert(0, str(Path(__file__).parent))  # the reference builder lives beside the tests (import-mode=importlib)
from direct_world import direct_world  # noqa: E402

SCENES = Path(__file__).resolve().parents[2] / "scenes"


_NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w.])")


def assert_same_usda(fresh: str, committed: str, what: str, rtol: float = 1e-6, atol: float = 1e-9) -> None:
    """The two texts are the same stage: identical apart from the numbers, which agree to ``rtol``/``atol``.

    Not byte for byte: a pose computed on another machine can differ in its last digit.
    """
    skel_f, skel_c = _NUMBER.sub("#", fresh).splitlines(), _NUMBER.sub("#", committed).splitlines()
    for i, (a, b) in enumerate(zip(skel_f, skel_c)):
        assert a == b, f"{what} line {i + 1} differs: {a.strip()!r} vs {b.strip()!r}"
    assert len(skel_f) == len(skel_c), f"{what}: {len(skel_f)} lines vs {len(skel_c)}"
    nf = np.array([float(x) for x in _NUMBER.findall(fresh)])
    nc = np.array([float(x) for x in _NUMBER.findall(committed)])
    bad = np.flatnonzero(~np.isclose(nf, nc, rtol=rtol, atol=atol))
    assert bad.size == 0, f"{what}: {bad.size} numbers differ, first {nf[bad[0]]!r} vs {nc[bad[0]]!r}"


def test_usda_comparison_tolerates_last_digits_only():
    a = "double x = 0.9374620339243531\nfloat3[] p = [(1, -2.5e-3, 0)]\nname J01_L_Hip"
    assert_same_usda(a, a.replace("0.9374620339243531", "0.937462033924353"), "t")
    for changed in (a.replace("0.937", "0.938"), a.replace("-2.5e-3", "-2.6e-3"), a.replace("J01", "J02"),
                    a.replace("float3", "double3"), a + "\nmore"):
        with pytest.raises(AssertionError):
            assert_same_usda(a, changed, "t")


def test_written_doubles_are_rounded_and_the_stage_is_untouched(tmp_path):
    from pxr import Gf, Sdf, Usd, UsdGeom

    from dreamwarp.sim.scene_usd import write_stage

    stage = Usd.Stage.CreateInMemory()
    x = UsdGeom.Xform.Define(stage, "/X")
    x.AddTranslateOp().Set(Gf.Vec3d(0.9349000000000001, -0.0, 1.0 / 3.0))
    x.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(0.9374620339243531, 0.06149455888400045, 0.0, -0.0))
    x.GetPrim().CreateAttribute("f", Sdf.ValueTypeNames.Float).Set(0.1)
    text = write_stage(stage, tmp_path / "x.usda").read_text()
    assert "double3 xformOp:translate = (0.9349, 0, 0.333333333)" in text
    assert "quatd xformOp:orient = (0.937462034, 0.0614945589, 0, 0)" in text
    assert "float f = 0.1\n" in text
    assert x.GetPrim().GetAttribute("xformOp:translate").Get()[0] == 0.9349000000000001  # the caller's stage


@pytest.mark.parametrize("file_name", sorted(DEFAULT_SCENES))
def test_committed_scenes_are_current(tmp_path, file_name):
    write_default_scene(file_name, tmp_path)
    fresh = (tmp_path / file_name).read_text()
    committed = (SCENES / file_name).read_text()
    assert_same_usda(fresh, committed, f"scenes/{file_name} is stale: run `dreamwarp scene author` (see commands/scene.py);")


# ---------------------------------------------------------------- same model as the direct path

_EXACT = ("joint_type", "joint_parent", "joint_child", "joint_dof_dim", "joint_q_start", "joint_qd_start",
          "joint_target_mode", "joint_articulation", "body_world")
_F32 = ("joint_target_ke", "joint_target_kd", "joint_limit_lower", "joint_limit_upper", "joint_armature",
        "joint_stiffness", "joint_damping", "joint_effort_limit", "joint_velocity_limit", "joint_axis", "joint_q",
        "joint_limit_ke", "joint_limit_kd")
_SHAPE = ("shape_type", "shape_scale", "shape_transform", "shape_material_mu", "shape_material_restitution",
          "shape_collision_group", "shape_margin", "shape_gap", "shape_material_mu_torsional", "shape_material_mu_rolling")


def _collision_shapes(b, body):
    flag = int(newton.ShapeFlags.COLLIDE_SHAPES)
    return [s for s in range(b.shape_count) if b.shape_body[s] == body and b.shape_flags[s] & flag]


def _filter_body_pairs(b):
    return {tuple(sorted((b.shape_body[s0], b.shape_body[s1]))) for s0, s1 in b.shape_collision_filter_pairs}


def assert_same_world(bu, bd, layout_u, layout_d):
    """Body/joint/DoF order, masses (1 %), inertia, PD gains, limits, shapes per body, filtering."""
    assert (bu.body_count, bu.joint_count, bu.joint_dof_count, bu.joint_coord_count, bu.articulation_count) == (
        bd.body_count, bd.joint_count, bd.joint_dof_count, bd.joint_coord_count, bd.articulation_count)
    assert [s.rsplit("/", 1)[-1] for s in bu.body_label[:52]] == list(BODY_NAMES)
    for f in _EXACT:
        assert list(getattr(bu, f)) == list(getattr(bd, f)), f
    for f in _F32:
        np.testing.assert_allclose(np.asarray(getattr(bu, f), np.float32), np.asarray(getattr(bd, f), np.float32),
                                   rtol=1e-6, atol=1e-6, err_msg=f)
    for f in ("joint_target_ke", "joint_target_kd"):  # the PD gains survive the per-degree round trip exactly
        assert np.array_equal(np.float32(getattr(bu, f)), np.float32(getattr(bd, f))), f
    assert not any(bu.joint_stiffness) and not any(bu.joint_damping)
    np.testing.assert_allclose(bu.body_mass, bd.body_mass, rtol=0.01)
    np.testing.assert_allclose(np.asarray(bu.body_inertia, np.float64), np.asarray(bd.body_inertia, np.float64),
                               rtol=0.01, atol=1e-8)
    for f in ("joint_X_p", "joint_X_c", "body_q", "body_com"):
        np.testing.assert_allclose(np.asarray(getattr(bu, f), np.float64), np.asarray(getattr(bd, f), np.float64),
                                   atol=1e-5, err_msg=f)
    np.testing.assert_allclose(bu.gravity, bd.gravity, atol=1e-6)
    for body in range(bd.body_count):
        su, sd = _collision_shapes(bu, body), _collision_shapes(bd, body)
        assert len(su) == len(sd), f"body {body}"
        for f in _SHAPE:
            a = np.asarray([getattr(bu, f)[s] for s in su], np.float64)
            c = np.asarray([getattr(bd, f)[s] for s in sd], np.float64)
            np.testing.assert_allclose(a, c, rtol=1e-5, atol=1e-6, err_msg=f"{f} of body {body}")
    assert _filter_body_pairs(bu) == _filter_body_pairs(bd)
    assert len(bu.shape_collision_filter_pairs) == len(bd.shape_collision_filter_pairs)
    for f in ("object_name", "object_body", "bodies", "joints", "coords", "dofs", "articulations"):
        assert getattr(layout_u, f) == getattr(layout_d, f), f
    np.testing.assert_allclose(layout_u.object_start_pos, layout_d.object_start_pos, atol=1e-6)
    np.testing.assert_allclose(layout_u.object_start_quat, layout_d.object_start_quat, atol=1e-6)
    hu, hd = layout_u.humanoid, layout_d.humanoid
    assert (hu.body_start, hu.joint_start, hu.coord_start, hu.dof_start) == (hd.body_start, hd.joint_start, hd.coord_start, hd.dof_start)
    assert hu.root_height == pytest.approx(hd.root_height, abs=1e-6) and hu.mass == pytest.approx(hd.mass, rel=1e-6)
    np.testing.assert_allclose(hu.offsets.numpy(), hd.offsets.numpy(), atol=1e-6)


@pytest.mark.parametrize("obj", ["box", "chair"])
def test_committed_scene_loads_as_the_direct_world(obj):
    bu, info = load_scene(SCENES / f"humanoid_{obj}.usda")
    bd, layout = direct_world(SimConfig(), get_object(obj))
    assert_same_world(bu, bd, info.layout, layout)
    assert info.object_name == obj and info.object_body == 52 and info.obstacle_shapes == ()
    assert info.body_names == (*BODY_NAMES, obj)
    g = info.ground
    assert (g.path, g.height) == ("/World/ground", 0.0)
    assert g.friction == pytest.approx(SimConfig().ground_friction) and g.restitution == pytest.approx(0.7)
    assert g.gap == pytest.approx(SimConfig().contact_gap)
    assert not any(t == newton.GeoType.PLANE for t in bu.shape_type)  # the simulator adds the shared ground


def test_humanoid_asset_loads_alone():
    b, info = load_scene(SCENES / "smplx_humanoid.usda", include_ground=True)
    assert b.body_count == 52 and info.object_body is None and info.layout is None and info.ground is None
    assert info.humanoid.mass == pytest.approx(74.07, abs=0.01)


def test_real_objects_load_as_the_direct_world(assets_dir):
    for name in ("largebox", "smallbox"):  # a scan (single hull, as world.py) and a points proxy
        obj = get_object(name, assets_dir)
        stage = author_scene(obj, collision="hull", visual=False)
        bu, info = load_scene(stage)
        bd, layout = direct_world(SimConfig(), obj)
        assert_same_world(bu, bd, info.layout, layout)


def _l_mesh() -> trimesh.Trimesh:
    xy = [(0.0, 0.0), (0.4, 0.0), (0.4, 0.2), (0.2, 0.2), (0.2, 0.4), (0.0, 0.4)]
    n, h = len(xy), 0.1
    verts = np.array([(x, y, 0.0) for x, y in xy] + [(x, y, h) for x, y in xy]) - (0.15, 0.15, 0.05)
    cap = [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)]
    faces = [(a, c, b) for a, b, c in cap] + [(a + n, b + n, c + n) for a, b, c in cap]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    m = trimesh.Trimesh(verts, np.array(faces), process=True)
    m.fix_normals()
    return m


def test_coacd_object_gets_convex_hull_colliders(tmp_path):
    mesh = _l_mesh()
    obj = ObjectAsset("lshape", mesh, surface_points(mesh), None, 200.0, "mesh", "test")
    stage = author_scene(obj, collision="coacd", coacd_params=CoacdParams(max_convex_hull=4), cache_dir=tmp_path)
    hulls = [p for p in stage.Traverse() if p.GetName().startswith("hull_")]
    assert len(hulls) >= 2
    assert all(p.GetAttribute("physics:approximation").Get() == "convexHull" for p in hulls)
    b, info = load_scene(stage)
    shapes = info.layout.object_shapes
    assert len(shapes) == len(hulls) and all(b.shape_type[s] == newton.GeoType.CONVEX_MESH for s in shapes)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    volume = sum(h.volume for h in convex_decomposition(mesh, CoacdParams(max_convex_hull=4), tmp_path))
    assert b.body_mass[info.object_body] == pytest.approx(200.0 * volume, rel=0.01)  # density x decomposition
    assert any(b.shape_type[s] == newton.GeoType.MESH for s in range(b.shape_count) if b.shape_body[s] == 52)  # visual


# ---------------------------------------------------------------- hand-authored variants

def test_hand_authored_variant_loads(tmp_path):
    """Another placement, an extra static obstacle (a Cube collider without RigidBodyAPI)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, UsdShade

    stage = Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(SCENES / "humanoid_chair.usda")))
    stage.GetPrimAtPath("/World/object").GetAttribute("xformOp:translate").Set(Gf.Vec3d(-0.8, 0.5, 0.3))
    wall = UsdGeom.Cube.Define(stage, "/World/wall")
    wall.CreateSizeAttr(1.0)
    wall.AddTranslateOp().Set(Gf.Vec3d(0.0, 2.0, 0.5))
    wall.AddScaleOp().Set(Gf.Vec3f(4.0, 0.2, 1.0))
    UsdPhysics.CollisionAPI.Apply(wall.GetPrim())
    # the object's material bound on the body prim only (Newton alone would ignore the inherited binding)
    for p in Usd.PrimRange(stage.GetPrimAtPath("/World/object")):
        UsdShade.MaterialBindingAPI(p).UnbindAllBindings()
        p.RemoveAPI(UsdShade.MaterialBindingAPI)
    slippery = UsdShade.Material.Define(stage, "/World/PhysicsMaterials/slippery")
    UsdPhysics.MaterialAPI.Apply(slippery.GetPrim()).CreateDynamicFrictionAttr(0.25)
    UsdShade.MaterialBindingAPI.Apply(stage.GetPrimAtPath("/World/object")).Bind(
        slippery, UsdShade.Tokens.weakerThanDescendants, "physics")
    out = tmp_path / "variant.usda"
    stage.GetRootLayer().Export(str(out))
    b, info = load_scene(out)
    assert len(info.obstacle_shapes) == 1
    s = info.obstacle_shapes[0]
    assert b.shape_body[s] == -1 and b.shape_type[s] == newton.GeoType.BOX
    np.testing.assert_allclose(b.shape_scale[s], (2.0, 0.1, 0.5), atol=1e-6)
    np.testing.assert_allclose(info.layout.object_start_pos, (-0.8, 0.5, 0.3), atol=1e-6)
    assert info.object_name == "chair" and b.body_count == 53
    assert [b.shape_material_mu[s] for s in info.layout.object_shapes] == pytest.approx([0.25] * 6)


def test_scene_referencing_the_humanoid_asset(tmp_path):
    """A user scene: the committed humanoid asset by reference, placed elsewhere, plus a new object."""
    from pxr import Gf, UsdGeom, UsdPhysics

    from dreamwarp.assets.humanoid_usd import new_stage
    from dreamwarp.sim.scene_usd import author_object

    stage = new_stage()
    UsdPhysics.Scene.Define(stage, "/World/PhysicsScene")
    h = stage.DefinePrim("/World/person")
    h.GetReferences().AddReference(str(SCENES / "smplx_humanoid.usda"))
    UsdGeom.Xformable(h).GetOrderedXformOps()[0].Set(Gf.Vec3d(1.0, 2.0, 0.95))
    ball = ObjectAsset("ball", trimesh.creation.icosphere(2, 0.1), np.zeros((1024, 3), np.float32), None, 200.0, "mesh", "test")
    author_object(stage, ball, ((2.0, 2.0, 0.1), (0.0, 0.0, 0.0, 1.0)), SimConfig(), collision="hull")
    b, info = load_scene(stage)
    assert info.humanoid_path == "/World/person" and info.object_name == "ball"
    assert b.joint_q[:3] == pytest.approx([1.0, 2.0, 0.95])
    np.testing.assert_allclose(b.body_mass[52], 200.0 * ball.mesh.convex_hull.volume, rtol=0.01)


# ---------------------------------------------------------------- malformed stages

def _box_stage():
    """A private copy of the committed box scene (Usd.Stage.Open would share the layer in memory)."""
    from pxr import Sdf, Usd

    return Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(SCENES / "humanoid_box.usda")))


def _expect(stage, *fragments):
    with pytest.raises(SceneError) as e:
        check_stage(stage, "test")
    for f in fragments:
        assert f in str(e.value), str(e.value)


def test_no_humanoid_articulation():
    from pxr import UsdPhysics

    s = _box_stage()
    root = s.GetPrimAtPath("/World/humanoid")
    root.RemoveAPI(UsdPhysics.ArticulationRootAPI)
    root.RemoveAppliedSchema("NewtonArticulationRootAPI")  # it includes PhysicsArticulationRootAPI
    _expect(s, "no humanoid articulation", "/World/humanoid/Pelvis")
    s = _box_stage()
    s.RemovePrim("/World/humanoid/L_Toe")
    _expect(s, "/World/humanoid", "L_Toe", "missing")


def test_dynamic_body_without_collision():
    s = _box_stage()
    s.RemovePrim("/World/object/collision")
    _expect(s, "/World/object:", "without a collision shape")


def test_missing_mass():
    from pxr import UsdPhysics

    s = _box_stage()
    s.GetPrimAtPath("/World/object").RemoveAPI(UsdPhysics.MassAPI)
    _expect(s, "/World/object/collision/box_00", "missing mass")
    s = _box_stage()
    s.GetPrimAtPath("/World/humanoid/L_Knee/collider").RemoveAPI(UsdPhysics.MassAPI)
    _expect(s, "/World/humanoid/L_Knee/collider", "missing mass")


def test_unsupported_joints():
    s = _box_stage()
    s.GetPrimAtPath("/World/humanoid/joints/J02_L_Knee").SetTypeName("PhysicsSphericalJoint")
    _expect(s, "/World/humanoid/joints/J02_L_Knee", "unsupported joint type PhysicsSphericalJoint")
    s = _box_stage()
    s.GetPrimAtPath("/World/humanoid/joints/J02_L_Knee").SetTypeName("PhysicsDistanceJoint")
    _expect(s, "/World/humanoid/joints/J02_L_Knee", "unsupported joint type PhysicsDistanceJoint")
    s = _box_stage()
    j = s.GetPrimAtPath("/World/humanoid/joints/J02_L_Knee")
    j.GetAttribute("limit:rotY:physics:low").Set(200.0)  # low > high = 180: rotY locked, 2 DoF left
    _expect(s, "J02_L_Knee", "rotY")
    from pxr import Sdf, UsdPhysics

    s = _box_stage()
    pin = UsdPhysics.FixedJoint.Define(s, "/World/pin")
    pin.CreateBody1Rel().SetTargets([Sdf.Path("/World/object")])
    _expect(s, "/World/pin", "unsupported joint", "free body")


def test_joint_names_out_of_table_order():
    from pxr import Sdf

    s = _box_stage()
    layer = s.GetRootLayer()
    edit = Sdf.BatchNamespaceEdit()
    edit.Add("/World/humanoid/joints/J12_Neck", "/World/humanoid/joints/J99_Neck")  # Neck now sorts after R_Thumb3
    assert layer.Apply(edit)
    with pytest.raises(SceneError, match=r"/World/humanoid: Newton ordered body \d+"):
        load_scene(s)


def test_unreadable_files(tmp_path):
    with pytest.raises(SceneError, match="no such USD file"):
        open_stage(tmp_path / "missing.usda")
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\ndef Xform \"a\" {{{")
    with pytest.raises(SceneError, match="bad.usda"):
        open_stage(bad)


def test_cli_author_and_check(tmp_path, capsys):
    from dreamwarp.cli import main

    out = tmp_path / "box.usda"
    assert main(["scene", "author", "--object", "box", "--out", str(out)]) == 0
    assert_same_usda(out.read_text(), (SCENES / "humanoid_box.usda").read_text(), "scene author --object box")
    assert main(["scene", "author", "--object", "nosuchthing", "--out", str(tmp_path / "x.usda")]) == 2
    from pxr import UsdPhysics

    s = _box_stage()
    s.GetPrimAtPath("/World/object").RemoveAPI(UsdPhysics.MassAPI)
    bad = tmp_path / "bad.usda"
    s.GetRootLayer().Export(str(bad))
    capsys.readouterr()
    assert main(["scene", "check", str(bad)]) == 1
    cap = capsys.readouterr()  # the answer is one error line on stderr (docs/errors.md), stdout stays empty
    err = cap.err.strip().splitlines()[-1]
    assert cap.out == "" and err.startswith("error: INVALID scene: ") and "/World/object/collision/box_00: missing mass" in err


def test_cli_check_prints_the_bodies(capsys):
    from dreamwarp.cli import main

    assert main(["scene", "check", str(SCENES / "humanoid_chair.usda"), "--bodies"]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "object 'chair' /World/object: body 52" in out and "R_Thumb3" in out


# ---------------------------------------------------------------- simulation

@pytest.mark.slow
def test_two_worlds_stand_under_mujoco():
    b, info = load_scene(SCENES / "humanoid_box.usda")
    scene = newton.ModelBuilder(gravity=tuple(b.gravity))
    scene.replicate(b, 2)
    g = info.ground
    scene.add_ground_plane(height=g.height, cfg=newton.ModelBuilder.ShapeConfig(mu=g.friction, restitution=g.restitution, margin=0.0, gap=g.gap))
    model = scene.finalize(device="cpu")
    solver = newton.solvers.SolverMuJoCo(model, njmax=400, nconmax=96)
    s0, s1, ctrl = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    dt = SimConfig().physics_dt
    for _ in range(round(0.5 / dt)):
        s0.clear_forces()
        solver.step(s0, s1, ctrl, None, dt)
        s0, s1 = s1, s0
    q = s0.body_q.numpy().reshape(2, b.body_count, 7)
    assert np.isfinite(q).all()
    assert (q[:, 0, 2] > 0.8).all()  # pelvis stays up
    box_z = q[:, info.object_body, 2]
    assert np.allclose(box_z, 0.15, atol=0.01)  # the 0.3 m box rests on the shared ground
