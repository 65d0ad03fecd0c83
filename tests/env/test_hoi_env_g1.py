# SPDX-License-Identifier: MIT
"""The G1 with hands as the env's robot (docs/task.md#the-g1-and-its-retargeting): built from its URDF, stepped with PD targets, its tracked
bodies and camera where the URDF puts them, its reference the clip's SMPL-X key bodies.

The forward kinematics below is this test's own (URDF joint origins and axes with numpy, nothing of
dreamwarp.assets.g1), so a wrong link order, joint frame or DoF order in the build shows up as a position error.
Skips without ../shared (the asset is not in git). The values of a G1 step (reward factors, terminations, every
observation group) are checked against an independent model in test_hoi_env_g1_reference.py (the mini G1).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch
from dreamwarp.kernels.depth_camera import DepthCameraConfig

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.sim.state import ResetState
from dreamwarp.tasks.student_observation import proprio_dim
from dreamwarp.tasks.teacher_observation import teacher_obs_dim

N = 2


def _rot(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    return _rot((0, 0, 1), y) @ _rot((0, 1, 0), p) @ _rot((1, 0, 0), r)


def urdf_fk(urdf, q: dict[str, float], root: np.ndarray) -> dict[str, np.ndarray]:
    """World 4x4 pose of every link: root [4, 4], q joint name -> angle (rad)."""
    joints = ET.parse(urdf).getroot().findall("joint")
    pose = {"pelvis": root}
    pending = list(joints)
    while pending:
        for j in list(pending):
            parent, child = j.find("parent").get("link"), j.find("child").get("link")
            if parent not in pose:
                continue
            o = j.find("origin")
            t = np.eye(4)
            if o is not None:
                t[:3, :3] = _rpy(*map(float, o.get("rpy", "0 0 0").split()))
                t[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
            if j.get("type") == "revolute":
                r = np.eye(4)
                r[:3, :3] = _rot([float(v) for v in j.find("axis").get("xyz").split()], q[j.get("name")])
                t = t @ r
            pose[child] = pose[parent] @ t
            pending.remove(j)
    return pose


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.fixture(scope="module")
def g1(assets_dir):
    from dreamwarp.assets.robots import get_robot

    return get_robot("g1", assets_dir)


@pytest.fixture(scope="module")
def g1_env(g1):
    cam = DepthCameraConfig(offset_jitter=0.0, pitch_jitter_rad=0.0)
    cfg = HoiEnvConfig(num_envs=N, object_name="box", camera=True, camera_cfg=cam,
                       groups=("teacher", "proprio", "goal", "privileged"))
    return HoiEnv(cfg, load_clips(None).clips, robot=g1)


def test_the_spec_is_the_urdf(g1):
    assert (g1.num_bodies, g1.num_dofs) == (59, 43)
    assert abs(g1.total_mass() - 34.39) < 0.01  # README: 34.39 kg
    kp, kd = g1.pd_gains()
    names = g1.dof_names
    for n, p, d in zip(names, kp.tolist(), kd.tolist()):
        want = (500, 50) if any(k in n for k in ("hip", "knee", "ankle")) else (300, 30) if any(
            k in n for k in ("waist", "shoulder", "elbow")) else (200, 20) if "wrist" in n else (100, 10)
        assert (p, d) == want, n
    off, scale = g1.action_offset_scale(offset_quirk=True, knee_quirk=True)  # quirks are SMPL-X's: ignored
    lo, hi = g1.dof_limits()
    assert torch.allclose(off - scale, lo) and torch.allclose(off + scale, hi)
    # InterMimic keyIndex: left hip yaw follows L_Hip (1), the right thumb tip R_Thumb3 (51)
    assert g1.clip_body_ids[g1.body_index("left_hip_yaw_link")] == 1
    assert g1.clip_body_ids[g1.body_index("right_hand_thumb_tip_link")] == 51
    assert g1.body_names[g1.camera_mount_body] == "d435_link"


def test_key_bodies_and_camera_follow_the_urdf(g1, g1_env):
    env = g1_env
    gen = torch.Generator().manual_seed(3)
    lo, hi = g1.dof_limits(torch.float64)
    q = (lo + (hi - lo) * torch.rand(g1.num_dofs, generator=gen, dtype=torch.float64)).float()
    yaw = 0.7
    root_quat = torch.tensor([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)], dtype=torch.float32)
    root_pos = torch.tensor([0.3, -0.2, 1.1])
    d = env.sim.default_state
    env.sim.reset(torch.arange(N), ResetState(root_pos.expand(N, 3), root_quat.expand(N, 4), q.expand(N, -1),
                                              d.obj_pos.expand(N, 3), d.obj_quat.expand(N, 4)))
    root = np.eye(4)
    root[:3, :3] = _quat_to_matrix(root_quat.numpy().astype(np.float64))
    root[:3, 3] = root_pos.numpy()
    fk = urdf_fk(g1.urdf, dict(zip(g1.dof_names, q.double().tolist())), root)
    s = env.sim.state
    for b in list(g1.key_body_ids) + [g1.camera_mount_body]:
        name = g1.body_names[b]
        assert np.allclose(s.body_pos[0, b].numpy(), fk[name][:3, 3], atol=2e-4), name
        assert np.allclose(_quat_to_matrix(s.body_quat[0, b].double().numpy()), fk[name][:3, :3], atol=1e-4), name
    # the camera rides on d435_link with no offset: its rendered pose is the link's
    env.camera.render(env.sim.state_0.body_q)
    cam = env.camera.camera_xf.numpy()[0]
    assert np.allclose(cam[:3], fk["d435_link"][:3, 3], atol=2e-4)
    assert np.allclose(_quat_to_matrix(cam[3:7].astype(np.float64)), fk["d435_link"][:3, :3], atol=1e-4)


def test_reference_is_the_clip_key_bodies_scaled(g1, g1_env):
    env = g1_env
    clip = load_clips(None).clips[env.motion.names.index(env.motion.names[0])]
    ref = env.motion.data
    key = list(g1.key_body_ids)
    from dreamwarp.assets.g1 import KEY_INDEX, SCALING

    want = clip.body_pos[:, list(KEY_INDEX)].clone()
    want[..., :2] *= SCALING
    assert torch.allclose(ref["body_pos"][0, : clip.num_frames][:, key], want, atol=1e-6)
    assert torch.allclose(ref["obj_pos"][0, : clip.num_frames, :2], clip.obj_pos[:, :2] * SCALING, atol=1e-6)
    assert torch.allclose(ref["root_pos"][0, : clip.num_frames, :2], clip.root_pos[:, :2] * SCALING, atol=1e-6)
    assert torch.allclose(ref["joint_q"][0, 0], torch.tensor(g1.init_dof))


def test_env_steps_the_g1_with_pd_targets(g1, g1_env):
    env = g1_env
    obs = env.reset()
    assert env.num_actions == 43 and env.sim.targets.shape == (N, 43)
    assert obs["teacher"].shape == (N, teacher_obs_dim(env.teacher_cfg))
    assert obs["proprio"].shape == (N, proprio_dim(g1)) == (N, 3 + 4 + 2 * 43 + 13 * 59 + 59)
    assert obs["image"].shape[0] == N
    assert env.term_cfg.termination_height == 0.15 and env.reward_cfg.rotation_body_ids == g1.key_body_ids
    # the actions whose PD targets are the initial pose: the robot keeps standing
    off, scale = g1.action_offset_scale()
    a = ((torch.tensor(g1.init_dof) - off) / scale).expand(N, -1)
    for _ in range(6):
        obs, reward, _, _, info = env.step(a)
        assert torch.isfinite(reward).all() and (reward >= 0).all()
    assert torch.allclose(env.sim.targets, torch.tensor(g1.init_dof).expand(N, -1), atol=1e-5)
    assert (env.sim.state.root_pos[:, 2] > 0.6).all()
    assert torch.isfinite(info["key_body_error"]).all() and torch.isfinite(obs["teacher"]).all()


def test_two_tiny_teacher_iterations_on_the_g1(g1, assets_dir, tiny_teacher_config, tmp_path):
    import json

    from dreamwarp.learn.runners.teacher import load_teacher, train_teacher
    from dreamwarp.tasks.teacher_observation import TeacherObsConfig

    cfg = tiny_teacher_config("box", robot="g1", assets=str(assets_dir), iterations=2)
    runner = train_teacher(cfg, tmp_path / "g1")
    assert len(runner.history) == 2
    assert json.loads((tmp_path / "g1" / "config.json").read_text())["robot"] == "g1"
    policy, saved = load_teacher(tmp_path / "g1" / "model_000002.pt")
    assert saved.robot == "g1" and policy.action_dim == 43
    assert policy.obs_dim == teacher_obs_dim(TeacherObsConfig().for_robot(g1))


@pytest.mark.long  # ~60 s: the default run covers the ik library and env reset (tests/data/test_motion_library_ik.py)
def test_two_tiny_teacher_iterations_on_the_g1_ik_reference(assets_dir, tiny_teacher_config, tmp_path, monkeypatch):
    """``robot="g1-ik"``: the run's reference is the IK retargeting (few IK steps here, a private cache); its
    episodes start on that reference, so the first reset's key bodies sit on it, and a second build reads the cache."""
    import dataclasses

    from dreamwarp.assets import motion_ik_cache
    from dreamwarp.assets.motion_ik import MotionIKConfig
    from dreamwarp.learn.runners.teacher import load_teacher, train_teacher

    monkeypatch.setattr(motion_ik_cache, "DEFAULT_IK_CONFIG", dataclasses.replace(MotionIKConfig(), iterations=30))
    monkeypatch.setattr(motion_ik_cache, "default_cache_dir", lambda: tmp_path / "ik")
    cfg = tiny_teacher_config("box", robot="g1-ik", assets=str(assets_dir), iterations=2)
    runner = train_teacher(cfg, tmp_path / "run")
    assert len(runner.history) == 2
    policy, saved = load_teacher(tmp_path / "run" / "model_000002.pt")
    assert saved.robot == "g1-ik" and policy.action_dim == 43
    cached = sorted((tmp_path / "ik").glob("*.npz"))
    assert cached, "the IK motions were not cached"
    # a fresh env of the run reads them (the solver would raise) and resets onto its reference
    monkeypatch.setattr(motion_ik_cache, "retarget_clips", lambda *a, **k: (_ for _ in ()).throw(AssertionError("IK re-run")))
    from dreamwarp.learn.runners.teacher import make_env

    env = make_env(saved, num_envs=2)
    env.reset()
    key = list(env.robot.key_body_ids)
    ref = env.motion.reference(env.clip, env.progress).body_pos[:, 0][:, key]
    assert (env.sim.state.body_pos[:, key] - ref).norm(dim=-1).mean() < 0.02


def mjcf_fk(xml, q: dict[str, float], root: np.ndarray) -> dict[str, np.ndarray]:
    """World 4x4 pose of every MJCF body: body pos / quat (wxyz) in the parent, then its hinge (axis, angle)."""
    out = {}

    def visit(body, parent: np.ndarray) -> None:
        t = np.eye(4)
        t[:3, 3] = [float(v) for v in body.get("pos", "0 0 0").split()]
        w, x, y, z = (float(v) for v in body.get("quat", "1 0 0 0").split())
        t[:3, :3] = _quat_to_matrix(np.array([x, y, z, w]) / np.linalg.norm([x, y, z, w]))
        j = body.find("joint")
        if j is not None:
            r = np.eye(4)
            r[:3, :3] = _rot([float(v) for v in j.get("axis").split()], q[j.get("name")])
            t = t @ r
        out[body.get("name")] = pose = parent @ t
        for child in body.findall("body"):
            visit(child, pose)

    base = ET.parse(xml).getroot().find("worldbody/body")
    out[base.get("name")] = root
    for child in base.findall("body"):
        visit(child, root)
    return out


def test_the_handless_g1_follows_its_mjcf(assets_dir):
    from dreamwarp.assets.objects import get_object
    from dreamwarp.assets.robots import get_robot
    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.simulator import Simulator

    r = get_robot("g1-nohands", assets_dir)
    assert (r.num_bodies, r.num_dofs, len(r.key_body_ids)) == (33, 29, 13)
    sim = Simulator(SimConfig(num_worlds=1), get_object("box"), None, r)
    lo, hi = r.dof_limits(torch.float64)
    q = (lo + (hi - lo) * torch.rand(r.num_dofs, generator=torch.Generator().manual_seed(5), dtype=torch.float64)).float()
    d = sim.default_state
    sim.reset(torch.arange(1), ResetState(torch.tensor([[0.2, 0.1, 1.0]]), d.root_quat, q[None], d.obj_pos, d.obj_quat))
    root = np.eye(4)
    root[:3, 3] = [0.2, 0.1, 1.0]
    fk = mjcf_fk(r.urdf, dict(zip(r.dof_names, q.double().tolist())), root)
    for b in r.key_body_ids:
        assert np.allclose(sim.state.body_pos[0, b].numpy(), fk[r.body_names[b]][:3, 3], atol=2e-4), r.body_names[b]
    init = torch.tensor(r.init_dof)[None]
    sim.reset(torch.arange(1), ResetState(torch.tensor([[0.0, 0.0, r.init_root_height]]), d.root_quat, init, d.obj_pos, d.obj_quat))
    for _ in range(15):
        sim.step(init)
    assert sim.state.root_pos[0, 2] > 0.6  # PD hold of the initial pose: still standing after 0.5 s
