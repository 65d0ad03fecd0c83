# SPDX-License-Identifier: MIT
"""Depth + segmentation camera: analytic scenes, the resize against torch, and Newton's SensorCamera."""

from __future__ import annotations

import math

import newton
import numpy as np
import pytest
import torch
import torch.nn.functional as F
import warp as wp

from dreamwarp.kernels.depth_camera import DepthCamera, DepthCameraConfig, pixel_directions

STILL = DepthCameraConfig(offset_jitter=0.0, pitch_jitter_rad=0.0)


def _sync() -> None:
    """Order Warp's stream (eval_fk, SensorCamera) against torch's (our camera, reads, writes)."""
    wp.synchronize()
    if torch.cuda.is_available():
        torch.cuda.synchronize()


def _state(model):
    state = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    _sync()
    return state


def _mount_builder(height: float = 1.0):
    """A one-body 'humanoid' at (0, 0, height) whose sphere (r = 0.12) contains the camera (0.1 ahead)."""
    b = newton.ModelBuilder()
    body = b.add_body(xform=wp.transform((0.0, 0.0, height), wp.quat_identity()), label="pelvis")
    b.add_shape_sphere(body, radius=0.12)
    return b, body


def test_box_straight_ahead_gives_exact_depth_and_object_id(device):
    b, pelvis = _mount_builder(1.0)
    obj = b.add_body(xform=wp.transform((1.1 + 0.2, 0.0, 1.0), wp.quat_identity()), label="box")
    b.add_shape_box(obj, hx=0.2, hy=3.0, hz=3.0)  # its near face x = 1.1 fills the view
    model = b.finalize(device=device)
    cam = DepthCamera(model, torch.tensor([[pelvis]]), torch.tensor([obj]), STILL)
    cam.set_object_types(torch.tensor([3]))
    img = cam.render(_state(model).body_q).cpu()
    # z-depth 1.0 m on every pixel (the face is perpendicular to the view axis); the pelvis sphere
    # around the camera is not seen (front faces only)
    torch.testing.assert_close(cam.depth_raw.cpu(), torch.ones(1, 60, 80), atol=2e-6, rtol=0)
    assert cam.seg_raw.unique().tolist() == [2 + 3]
    torch.testing.assert_close(img[:, 0], torch.full((1, 32, 32), 0.5), atol=2e-6, rtol=0)
    torch.testing.assert_close(img[:, 1], torch.ones(1, 32, 32))
    assert cam.seg.unique().tolist() == [5]


def test_ground_under_pitched_camera_is_analytic_per_pixel(device):
    h, pitch = 0.9, 0.35  # camera height (m), looking down by 0.35 rad
    b, pelvis = _mount_builder(h)
    b.add_ground_plane()
    model = b.finalize(device=device)
    cfg = DepthCameraConfig(offset_jitter=0.0, pitch_jitter_rad=0.0, pitch_rad=pitch)
    cam = DepthCamera(model, torch.tensor([[pelvis]]), torch.tensor([-1]), cfg)
    cam.render(_state(model).body_q)
    f = 40.0 / math.tan(math.radians(55.0))
    bdown = (torch.arange(60, dtype=torch.float64) + 0.5 - 30.0) / f  # camera-frame downward slope per row
    denom = math.sin(pitch) + bdown * math.cos(pitch)
    z = torch.where(denom > 0, h / denom, torch.full_like(denom, math.inf))[:, None].expand(60, 80)
    got = cam.depth_raw[0].double().cpu()
    hit = torch.isfinite(z)
    assert 0 < int(hit[:, 0].sum()) < 60  # the horizon is in view
    torch.testing.assert_close(got[hit], z[hit], rtol=2e-5, atol=0)
    assert bool(torch.isinf(got[~hit]).all())
    assert cam.seg_raw.unique().tolist() == [0]
    # along the view axis the ground is at h / sin(pitch): rows 29/30 straddle it and 1/z is linear in the row
    assert float(2.0 / (1.0 / got[29, 40] + 1.0 / got[30, 40])) == pytest.approx(h / math.sin(pitch), rel=1e-5)
    # G.5 post-processing on the raw image, then the resize
    proc = torch.where(got < 0.15, 0.0, got.clamp(max=2.0) / 2.0).float()
    ref = F.interpolate(proc[None, None], size=(32, 32), mode="bilinear", align_corners=False, antialias=True)[0, 0]
    torch.testing.assert_close(cam.image[0, 0].cpu(), ref, atol=1e-5, rtol=0)


def test_ids_humanoid_object_ground_and_near_clip():
    b, pelvis = _mount_builder(1.0)
    arm = b.add_body(xform=wp.transform((0.6, 0.4, 1.0), wp.quat_identity()), label="arm")
    b.add_shape_capsule(arm, radius=0.05, half_height=0.3)  # upright capsule, left of centre
    near = b.add_body(xform=wp.transform((0.2, -0.05, 1.06), wp.quat_identity()), label="hand")
    b.add_shape_box(near, hx=0.02, hy=0.05, hz=0.05)  # 0.08 m ahead of the camera: clipped to 0
    obj = b.add_body(xform=wp.transform((1.5, -0.5, 0.3), wp.quat_identity()), label="obj")
    b.add_shape_box(obj, hx=0.2, hy=0.2, hz=0.3)
    b.add_ground_plane()
    model = b.finalize(device="cpu")
    cam = DepthCamera(model, torch.tensor([[pelvis, arm, near]]), torch.tensor([obj]), STILL)
    cam.render(_state(model).body_q)
    d = torch.tensor(pixel_directions(80, 60, 110.0)).view(60, 80, 3)
    seg = cam.seg_raw[0]
    assert set(seg.unique().tolist()) == {0, 1, 2}

    def pix(p):  # pixel of a camera-frame point (camera at (0.1, 0, 1.0), identity rotation)
        c = torch.tensor(p) - torch.tensor([0.1, 0.0, 1.0])
        cos = (d * (c / c.norm())).sum(-1)
        return divmod(int(cos.argmax()), 80)

    assert seg[pix((0.55, 0.4, 1.0))] == 1  # the arm capsule
    r, c = pix((0.18, -0.05, 1.06))
    assert seg[r, c] == 1 and float(cam.depth_raw[0, r, c]) == pytest.approx(0.08, abs=1e-5)
    r, c = pix((1.3, -0.5, 0.3))
    assert seg[r, c] == 2 and float(cam.depth_raw[0, r, c]) == pytest.approx(1.2, abs=1e-5)
    assert float(cam.depth_raw[0, 59, 40]) > 0.15  # the ground in the bottom rows


def test_jitter_and_pose_follow_the_mount_body():
    b, pelvis = _mount_builder(1.0)
    b.add_ground_plane()
    scene = newton.ModelBuilder()
    scene.replicate(b, 3)
    model = scene.finalize(device="cpu")
    state = _state(model)
    q = torch.tensor([0.0, 0.0, math.sin(0.3), math.cos(0.3)])  # yaw 0.6 rad
    bq = wp.to_torch(state.body_q)
    bq[:, 3:] = q
    cam = DepthCamera(model, torch.arange(3)[:, None], torch.full((3,), -1), DepthCameraConfig(), seed=1)
    assert float(cam.jitter_offset.abs().max()) <= 0.01 and float(cam.jitter_pitch.abs().max()) <= 0.087
    assert float(cam.jitter_pitch.std()) > 0
    cam.render(state.body_q)
    from dreamwarp.rotations import quat_apply, quat_from_axis_angle, quat_mul

    xf = wp.to_torch(cam.camera_xf)
    pos = bq[:, :3] + quat_apply(q.expand(3, 4), torch.tensor([0.1, 0.0, 0.0]) + cam.jitter_offset)
    rot = quat_mul(q.expand(3, 4), quat_from_axis_angle(torch.tensor([0.0, 1.0, 0.0]).expand(3, 3), cam.jitter_pitch))
    torch.testing.assert_close(xf[:, :3], pos, atol=1e-6, rtol=0)
    torch.testing.assert_close(xf[:, 3:] * torch.sign(xf[:, 6:7]), rot * torch.sign(rot[:, 3:4]), atol=1e-6, rtol=0)
    old = cam.jitter_pitch.clone()
    cam.resample_jitter(torch.tensor([1]))
    assert cam.jitter_pitch[0] == old[0] and cam.jitter_pitch[1] != old[1]


def test_resize_matches_torch_interpolate(device):
    b, pelvis = _mount_builder(1.0)
    model = b.finalize(device=device)
    cam = DepthCamera(model, torch.tensor([[pelvis]]), torch.tensor([-1]), STILL)
    g = torch.Generator().manual_seed(0)
    z = torch.rand(1, 60, 80, generator=g) * 3.0
    z[0, 5:9, 10:20] = math.inf
    seg = torch.randint(0, 5, (1, 60, 80), generator=g, dtype=torch.int32)
    cam.depth_raw.copy_(z)
    cam.seg_raw.copy_(seg)
    cam.reduce()
    image, small_seg = cam.image.cpu(), cam.seg.cpu()
    proc = torch.where(z < 0.15, 0.0, z.clamp(max=2.0) / 2.0)
    both = torch.stack([proc, (seg >= 2).float()], dim=1)
    ref = F.interpolate(both, size=(32, 32), mode="bilinear", align_corners=False, antialias=True)
    torch.testing.assert_close(image, ref, atol=1e-5, rtol=0)
    ref_seg = F.interpolate(seg[:, None].float(), size=(32, 32), mode="nearest-exact")[:, 0].int()
    torch.testing.assert_close(small_seg, ref_seg)


def _humanoid_like_env():
    """Sphere pelvis, capsule torso/legs/arms, box hands and an icosphere-ish mesh object."""
    import trimesh

    b = newton.ModelBuilder()
    bodies = []

    def body(pos, label):
        i = b.add_body(xform=wp.transform(pos, wp.quat_identity()), label=label)
        bodies.append(i)
        return i

    pelvis = body((0.0, 0.0, 0.9), "pelvis")
    b.add_shape_sphere(pelvis, radius=0.1)
    torso = body((-0.05, 0.0, 1.25), "torso")
    b.add_shape_capsule(torso, radius=0.12, half_height=0.15)
    for side in (1, -1):
        leg = body((0.05, 0.1 * side, 0.45), f"leg{side}")
        b.add_shape_capsule(leg, radius=0.06, half_height=0.35)
        arm = body((0.35, 0.2 * side, 1.05), f"arm{side}")
        b.add_shape_capsule(arm, radius=0.04, half_height=0.2,
                            xform=wp.transform((0, 0, 0), wp.quat_from_axis_angle(wp.vec3(0, 1, 0), 1.2)))
        hand = body((0.6, 0.22 * side, 0.95), f"hand{side}")
        b.add_shape_box(hand, hx=0.05, hy=0.02, hz=0.04)
    obj = b.add_body(xform=wp.transform((1.0, 0.0, 0.3), wp.quat_identity()), label="object")
    tm = trimesh.creation.icosphere(subdivisions=2, radius=0.25)
    tm.vertices *= np.array([1.0, 1.6, 1.2])
    b.add_shape_mesh(obj, mesh=newton.Mesh(np.float32(tm.vertices), np.int32(tm.faces).ravel()))
    return b, bodies, obj


@pytest.mark.slow
def test_agrees_with_newton_sensor_camera(device):
    from newton.sensors import SensorCamera

    env, bodies, obj = _humanoid_like_env()
    n = 3
    scene = newton.ModelBuilder()
    scene.replicate(env, n)
    scene.add_ground_plane()
    model = scene.finalize(device=device)
    state = _state(model)
    per = env.body_count
    bq = wp.to_torch(state.body_q).view(n, per, 7)
    g = torch.Generator().manual_seed(3)
    bq[1:, :, :3] += 0.02 * torch.randn(n - 1, per, 3, generator=g).to(bq.device)  # worlds 1, 2: moved bodies
    bq[2, obj, 3:] = torch.tensor([0.0, 0.0, math.sin(0.4), math.cos(0.4)], device=bq.device)
    _sync()
    hum = torch.tensor([[w * per + i for i in bodies] for w in range(n)])
    cfg = DepthCameraConfig(offset=(0.15, 0.0, 0.0), pitch_rad=0.3, write_shape_index=True)  # outside the pelvis
    cam = DepthCamera(model, hum, torch.tensor([w * per + obj for w in range(n)]), cfg, seed=2)
    cam.render(state.body_q)

    _sync()
    model.bvh_refit_shapes(state)
    sensor = SensorCamera(model, load_textures=False)
    depth = sensor.allocate_image_depth_forward(n, 80, 60)
    sid = sensor.allocate_image_shape_index(n, 80, 60)
    xf, rays = cam.newton_camera_transforms(), cam.newton_camera_rays()
    _sync()
    sensor.update(state, xf, rays, forward_depth_image=depth, shape_index_image=sid)
    _sync()
    theirs_sid = wp.to_torch(sid).view(torch.int32).cpu()  # 0xFFFFFFFF = -1 = miss
    theirs_z = wp.to_torch(depth).cpu()
    ours_sid, ours_z, ours_seg = cam.shape_raw.cpu(), cam.depth_raw.cpu(), cam.seg_raw.cpu()
    same = ours_sid == theirs_sid
    assert float(same.float().mean()) > 0.995, f"shape index agreement {float(same.float().mean()):.4f}"
    hit = same & (ours_sid >= 0)
    for kind in (0, 1, 2):  # the scene shows ground, humanoid and object
        assert bool((ours_seg[hit] == kind).any())
    torch.testing.assert_close(ours_z[hit], theirs_z[hit], rtol=1e-4, atol=1e-5)
    # the tile culling changes nothing: one tile for the whole image, and tiles that do not divide it
    for tw, th in ((80, 60), (7, 9)):
        other = DepthCamera(model, hum, torch.tensor([w * per + obj for w in range(n)]),
                            DepthCameraConfig(**{**cfg.__dict__, "tile_width": tw, "tile_height": th}), seed=2)
        other.render(state.body_q)
        assert torch.equal(other.shape_raw.cpu(), ours_sid) and torch.equal(other.depth_raw.cpu(), ours_z)
        assert torch.equal(other.image.cpu(), cam.image.cpu())


@pytest.mark.slow
def test_real_humanoid_scene_agrees_with_sensor_camera(device):
    """The project's SMPL-X humanoid reaching forward, a convex-hull object, the ground (no solver:
    forward kinematics only); camera at 0.125 m, outside the pelvis sphere, with jitter."""
    import trimesh
    from newton.sensors import SensorCamera

    from dreamwarp.assets import humanoid_newton as humanoid
    from dreamwarp.assets.smplx import BODY_NAMES

    env = newton.ModelBuilder()
    info = humanoid.add_humanoid(env)
    obj = env.add_body(xform=wp.transform((0.8, 0.0, 0.3), wp.quat_identity()), label="object")
    tm = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    tm.vertices *= np.array([0.2, 0.3, 0.3])
    env.add_shape_convex_hull(obj, mesh=newton.Mesh(np.float32(tm.vertices), np.int32(tm.faces).ravel()))
    n = 2
    scene = newton.ModelBuilder()
    scene.replicate(env, n)
    scene.add_ground_plane()
    model = scene.finalize(device=device)
    nc, per = env.joint_coord_count, env.body_count
    jq = wp.to_torch(model.joint_q).view(n, nc)
    for w, reach in enumerate((1.3, 1.0)):
        for name, sign in (("L_Shoulder", -1.0), ("R_Shoulder", 1.0)):
            jq[w, info.hinge_coord_start + (BODY_NAMES.index(name) - 1) * 3 + 2] = sign * reach
    state = _state(model)
    hum = torch.tensor([[w * per + info.body_start + b for b in range(52)] for w in range(n)])
    objs = torch.tensor([w * per + obj for w in range(n)])
    cam = DepthCamera(model, hum, objs, DepthCameraConfig(offset=(0.125, 0.0, 0.0), write_shape_index=True), seed=4)
    cam.render(state)
    sensor = SensorCamera(model, load_textures=False)
    depth = sensor.allocate_image_depth_forward(n, 80, 60)
    sid = sensor.allocate_image_shape_index(n, 80, 60)
    xf, rays = cam.newton_camera_transforms(), cam.newton_camera_rays()
    _sync()
    model.bvh_refit_shapes(state)
    sensor.update(state, xf, rays, forward_depth_image=depth, shape_index_image=sid)
    _sync()
    ours_sid, ours_z, seg = cam.shape_raw.cpu(), cam.depth_raw.cpu(), cam.seg_raw.cpu()
    same = ours_sid == wp.to_torch(sid).view(torch.int32).cpu()
    assert float(same.float().mean()) > 0.995
    hit = same & (ours_sid >= 0)
    assert {0, 1, 2} <= set(seg[hit].unique().tolist())  # ground, the arms/hands, the object
    torch.testing.assert_close(ours_z[hit], wp.to_torch(depth).cpu()[hit], rtol=1e-4, atol=1e-5)
