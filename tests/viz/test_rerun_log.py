# SPDX-License-Identifier: MIT
"""Rerun logging: written .rrd files read back with Rerun's own reader (rerun.chunk.RrdReader)."""

from __future__ import annotations

import socket

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamwarp.assets.objects import get_object
from dreamwarp.assets.smplx import BODY_NAMES, SMPLX_BODIES, body_index
from dreamwarp.viz import rerun_log as rl
from dreamwarp.viz.rerun_log import DEFAULT_STYLE as S

L_WRIST = body_index("L_Wrist")


def _write(tmp_path, fn) -> dict[str, rl.RrdEntity]:
    path = tmp_path / "t.rrd"
    rec = rl.open_recording("dreamwarp_test", out=path)
    fn(rec)
    rl.close_recording(rec)
    return rl.read_rrd(path)


def _world_point(ent: rl.RrdEntity, frame: int, local: np.ndarray) -> np.ndarray:
    """World position of a point given in the entity's frame, from the read-back Transform3D."""
    t = np.asarray(ent.latest_at("Transform3D:translation", frame))[0]
    q = np.asarray(ent.latest_at("Transform3D:quaternion", frame))[0]
    return t + Rotation.from_quat(q).apply(local)


def test_shapes_reproduce_the_geom_table():
    shapes = rl.humanoid_shapes()
    assert [s.name for s in shapes] == list(BODY_NAMES)
    for s, b in zip(shapes, SMPLX_BODIES):
        assert s.kind == b.geom.kind
        if s.kind == "capsule":  # Rerun capsules run from (0,0,0) to (0,0,length) before their pose
            end = np.asarray(s.translation) + Rotation.from_quat(s.quaternion).apply([0.0, 0.0, s.length])
            np.testing.assert_allclose(end, b.geom.b, atol=1e-6)
            np.testing.assert_allclose(s.translation, b.geom.a)
            assert s.radius == b.geom.size[0]
    assert rl.quat_z_to(np.array([0.0, 0.0, -2.0])) == (1.0, 0.0, 0.0, 0.0)


def test_contact_colors_and_bad_labels():
    c = rl.contact_colors(torch.tensor([[1.0, 0.0, -1.0]]))
    assert c.shape == (1, 3, 4) and tuple(c[0, 0]) == S.contact_on and tuple(c[0, 1]) == S.contact_free
    assert tuple(c[0, 2]) == S.contact_off
    assert tuple(rl.contact_colors(np.array([True]))[0]) == S.contact_on
    with pytest.raises(ValueError, match="-1, 0 or 1"):
        rl.contact_colors(np.array([2.0]))
    with pytest.raises(ValueError, match="-1, 0 or 1"):
        rl.contact_colors(np.array([0.5]))
    assert rl.change_rows(np.array([[1], [1], [2], [2], [1]])).tolist() == [0, 2, 4]


def test_humanoid_roundtrip_poses_geometry_and_contact_colours(tmp_path, clip_factory):
    clip = clip_factory(t=6)
    frames = np.arange(10, 16)  # any frame indices

    def log(rec):
        rl.log_humanoid_shapes(rec, "/h")
        rl.log_humanoid_poses(rec, "/h", clip.body_pos, clip.body_quat, frames, clip.fps, contact=clip.contact)

    data = _write(tmp_path, log)
    bodies = sorted(p for p in data if p.startswith("/h/"))
    assert bodies == sorted(f"/h/{n}" for n in BODY_NAMES)
    pelvis = data["/h/Pelvis"]
    f, rows = pelvis.temporal["Transform3D:translation"]
    assert f.tolist() == frames.tolist()
    np.testing.assert_allclose(rows[3][0], clip.body_pos[3, 0].numpy(), atol=1e-6)
    # the far end of the L_Knee capsule in the world, rebuilt from what Rerun stored, against FK
    knee = data["/h/L_Knee"]
    a = np.asarray(knee.static["Capsules3D:translations"])[0]
    q = np.asarray(knee.static["Capsules3D:quaternions"])[0]
    length = float(np.asarray(knee.static["Capsules3D:lengths"])[0])
    local_end = a + Rotation.from_quat(q).apply([0.0, 0.0, length])
    geom_b = np.asarray(SMPLX_BODIES[2].geom.b)
    expect = clip.body_pos[4, 2].numpy() + Rotation.from_quat(clip.body_quat[4, 2].numpy()).apply(geom_b)
    np.testing.assert_allclose(_world_point(knee, 14, local_end), expect, atol=1e-5)
    # L_Wrist labels -1, -1, 1, 1, 0, 0: colours sent only where they change
    wrist = data["/h/L_Wrist"]
    cf, _ = wrist.temporal["Boxes3D:colors"]
    assert cf.tolist() == [10, 12, 14]
    assert tuple(rl.unpack_rgba(wrist.latest_at("Boxes3D:colors", 13))[0]) == S.contact_on
    assert tuple(rl.unpack_rgba(wrist.latest_at("Boxes3D:colors", 11))[0]) == S.contact_off
    assert tuple(rl.unpack_rgba(wrist.latest_at("Boxes3D:colors", 15))[0]) == S.contact_free
    assert "Boxes3D:colors" not in wrist.static  # a static colour would override the contact colours


def test_object_mesh_pose_and_contact_colour(tmp_path, clip_factory):
    clip = clip_factory(t=5)
    box = get_object("box")

    def log(rec):
        rl.log_object_shape(rec, "/o", box.mesh)
        rl.log_object_poses(rec, "/o", clip.obj_pos, clip.obj_quat, np.arange(5), 30.0, obj_contact=clip.obj_contact)
        rl.log_object_shape(rec, "/no_mesh", None)

    data = _write(tmp_path, log)
    o = data["/o"]
    assert np.asarray(o.static["Mesh3D:vertex_positions"]).shape == (len(box.mesh.vertices), 3)
    corner = box.mesh.vertices[0]
    expect = clip.obj_pos[3].numpy() + Rotation.from_quat(clip.obj_quat[3].numpy()).apply(corner)
    np.testing.assert_allclose(_world_point(o, 3, corner), expect, atol=1e-5)
    assert tuple(rl.unpack_rgba(o.latest_at("Mesh3D:albedo_factor", 1))[0]) == S.object_free
    assert tuple(rl.unpack_rgba(o.latest_at("Mesh3D:albedo_factor", 4))[0]) == S.object_contact
    assert "TransformAxes3D:axis_length" in data["/no_mesh"].static


def test_scalars_depth_and_segmentation(tmp_path):
    vals = np.array([[0.0, 1.0], [0.5, 2.0], [1.0, 4.0]])
    depth = np.random.default_rng(0).random((3, 4, 5)).astype(np.float32)
    seg = np.random.default_rng(1).integers(0, 3, (3, 4, 5))

    def log(rec):
        rl.log_scalars(rec, "/plots/reward", vals, [0, 1, 2], 30.0, names=["world_0", "world_1"])
        rl.log_depth(rec, "/cam/depth", torch.from_numpy(depth), [0, 1, 2], 30.0)
        rl.log_segmentation(rec, "/cam/seg", seg, [0, 1, 2], 30.0, class_names=["background", "humanoid", "object"])

    data = _write(tmp_path, log)
    f, rows = data["/plots/reward"].temporal["Scalars:scalars"]
    assert f.tolist() == [0, 1, 2] and np.allclose(np.stack(rows), vals)
    assert data["/plots/reward"].static["SeriesLines:names"] == ["world_0", "world_1"]
    _, drows = data["/cam/depth"].temporal["DepthImage:buffer"]
    np.testing.assert_array_equal(np.asarray(drows[2][0], np.uint8).view(np.float32).reshape(4, 5), depth[2])
    fmt = data["/cam/depth"].static["DepthImage:format"][0]
    assert (fmt["width"], fmt["height"]) == (5, 4)
    _, srows = data["/cam/seg"].temporal["SegmentationImage:buffer"]
    np.testing.assert_array_equal(np.asarray(srows[1][0], np.uint8).view(np.uint16).reshape(4, 5), seg[1])
    assert "AnnotationContext:context" in data["/cam/seg"].static
    with pytest.raises(ValueError, match="class ids|ids must be"):
        rl.log_segmentation(None, "/x", -np.ones((1, 2, 2)), [0], 30.0)  # type: ignore[arg-type]


def test_worlds_logger_writes_every_world_columnar(tmp_path, clip_factory):
    clip = clip_factory(t=4)
    n = 3
    box = get_object("box")

    def log(rec):
        w = rl.WorldsLogger(rec, n, 30.0, spacing=2.0, object_meshes=[box.mesh])
        for t in range(4):
            w.append(t, clip.body_pos[t].expand(n, 52, 3), clip.body_quat[t].expand(n, 52, 4),
                     contact=clip.contact[t].expand(n, 52), obj_pos=clip.obj_pos[t].expand(n, 3),
                     obj_quat=clip.obj_quat[t].expand(n, 4), obj_contact=clip.obj_contact[t].expand(n),
                     ref_body_pos=clip.body_pos[t].expand(n, 52, 3) + 0.1, ref_body_quat=clip.body_quat[t].expand(n, 52, 4),
                     scalars={"reward": torch.arange(n) * float(t), "lr": 3e-4})
        assert w.flush() == 4 and w.flush() == 0

    data = _write(tmp_path, log)
    for i in range(n):
        root = f"/worlds/world_{i}"
        assert sum(p.startswith(f"{root}/humanoid/") for p in data) == 52
        assert sum(p.startswith(f"{root}/reference/") for p in data) == 52
        assert f"{root}/object" in data
        f, rows = data[f"{root}/humanoid/Pelvis"].temporal["Transform3D:translation"]
        assert f.tolist() == [0, 1, 2, 3]
        np.testing.assert_allclose(rows[2][0], clip.body_pos[2, 0].numpy(), atol=1e-6)
    offset = np.asarray(data["/worlds/world_1"].static["Transform3D:translation"])[0]
    assert offset.tolist() == [2.0, 0.0, 0.0]
    ghost = data["/worlds/world_0/reference/Head"].static["Ellipsoids3D:colors"]
    assert tuple(rl.unpack_rgba(ghost)[0]) == S.ghost
    f, rows = data["/worlds/plots/reward"].temporal["Scalars:scalars"]
    assert np.allclose(rows[3], [0.0, 3.0, 6.0])
    assert np.allclose(data["/worlds/plots/lr"].temporal["Scalars:scalars"][1][0], 3e-4)


def test_live_viewer_options_fail_clearly_without_a_viewer(tmp_path, monkeypatch):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(rl.ViewerUnavailable, match="no Rerun viewer listening"):
        rl.open_recording(connect=f"rerun+http://127.0.0.1:{port}/proxy")
    with pytest.raises(rl.ViewerUnavailable, match="not a Rerun gRPC URL"):
        rl.check_viewer_reachable("http://localhost:9876")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(rl.sys, "platform", "linux")
    with pytest.raises(rl.ViewerUnavailable, match="no display|no `rerun`"):
        rl.open_recording(spawn=True)
    with pytest.raises(ValueError, match="at least one"):
        rl.open_recording()
