# SPDX-License-Identifier: MIT
"""Retargeting a clip onto the G1 (dreamwarp.assets.motion_ik): the torch FK against the numpy URDF FK and
Newton's, the key-body targets' bone lengths and directions, the IK recovering a motion made by the FK, and a real
OMOMO pushing clip. Each runs on the mini G1 (tests/assets/fixtures; with a synthetic human clip) everywhere and on
the real G1 (with the OMOMO clip) where ../shared is."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamwarp.assets.g1 import (
    G1_NOHANDS_MJCF,
    G1_URDF,
    g1_nohands_spec,
    g1_spec,
    link_transforms,
)
from dreamwarp.assets.motion_ik import (
    MotionIKConfig,
    TreeFK,
    key_targets,
    key_tree,
    retarget_clip,
    solve_ik,
)
from dreamwarp.rotations import quat_from_rotvec


@pytest.fixture(scope="module")
def g1(g1_assets):
    return g1_spec(g1_assets / G1_URDF)


def _random_pose(spec, t: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    lo, hi = spec.dof_limits()
    q = lo + (hi - lo) * torch.rand(t, spec.num_dofs, generator=g)
    root = torch.randn(t, 3, generator=g) * 0.5 + torch.tensor([0.0, 0.0, 0.8])
    quat = quat_from_rotvec(torch.randn(t, 3, generator=g))
    return root, quat, q


def test_tree_fk_matches_the_numpy_urdf_fk(g1):
    _check_fk(g1)


def test_tree_fk_of_the_mjcf_matches_the_numpy_fk(assets_dir):
    _check_fk(g1_nohands_spec(assets_dir / G1_NOHANDS_MJCF))


def _check_fk(spec) -> None:
    fk = TreeFK(spec, dtype=torch.float64)
    root, quat, q = _random_pose(spec, 4, seed=1)
    pos, rot = fk(root.double(), quat.double(), q.double())
    assert pos.shape == (4, spec.num_bodies, 3) and rot.shape == (4, spec.num_bodies, 3, 3)
    for t in range(4):
        x = np.eye(4)
        x[:3, :3] = Rotation.from_quat(quat[t].numpy()).as_matrix()  # scipy: xyzw, as the clips
        x[:3, 3] = root[t].numpy()
        ref = link_transforms(fk.links, fk.joints, dict(zip(spec.dof_names, q[t].tolist(), strict=True)), x)
        want = np.stack([ref[n][:3, 3] for n in fk.names])
        want_rot = np.stack([ref[n][:3, :3] for n in fk.names])
        np.testing.assert_allclose(pos[t].numpy(), want, atol=1e-9)
        np.testing.assert_allclose(rot[t].numpy(), want_rot, atol=1e-9)


def test_tree_fk_matches_newton(g1):
    """Body origins after a simulator reset to random joint angles (Newton's eval_fk) against the torch FK."""
    from dreamwarp.assets.objects import get_object
    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.simulator import Simulator
    from dreamwarp.sim.state import ResetState

    n = 2
    sim = Simulator(SimConfig(device="cpu", num_worlds=n), get_object("box"), None, g1)
    root, quat, q = _random_pose(g1, n, seed=2)
    obj = torch.tensor([[5.0, 5.0, 0.3]]).expand(n, 3).clone()
    sim.reset(torch.arange(n), ResetState(root, quat, q, obj, torch.tensor([[0.0, 0.0, 0.0, 1.0]]).expand(n, 4).clone()))
    pos, _ = TreeFK(g1)(root, quat, q)
    assert torch.allclose(sim.state.body_pos, pos, atol=2e-5)


def test_key_tree_follows_the_robot(g1):
    names = [g1.bodies[b].name for b in g1.key_body_ids]
    parent = {names[k]: (names[p] if p >= 0 else "root") for k, p in enumerate(key_tree(g1))}
    assert parent["left_hip_yaw_link"] == "root" and parent["left_knee_link"] == "left_hip_yaw_link"
    assert parent["left_ankle_roll_link"] == "left_knee_link" and parent["torso_link"] == "root"
    assert parent["mid360_link"] == "torso_link" and parent["left_shoulder_yaw_link"] == "torso_link"
    assert parent["right_wrist_yaw_link"] == "right_elbow_link"
    assert parent["right_hand_thumb_tip_link"] == "right_wrist_yaw_link"


def _short(clip, frames: int):
    return dataclasses.replace(clip, **{f.name: getattr(clip, f.name)[:frames] for f in dataclasses.fields(clip)
                                        if isinstance(getattr(clip, f.name), torch.Tensor)})


def synthetic_human_clip(t: int = 40, seed: int = 0):
    """A T-frame SMPL-X clip from the generic skeleton's FK: the root walks and turns, every hinge swings smoothly
    (sines of 0.25 rad at 0.3-1 Hz about the zero pose); no object contact."""
    from dreamwarp.assets.kinematics import forward_kinematics, local_quat_from_hinges, rotvec_from_local_quat
    from dreamwarp.assets.smplx import generic_offsets
    from dreamwarp.data.clip import HoiClip
    from dreamwarp.rotations import quat_from_axis_angle

    g = torch.Generator().manual_seed(seed)
    time = torch.arange(t, dtype=torch.float32)[:, None] / 30.0
    freq, phase = 0.3 + 0.7 * torch.rand(153, generator=g), 2.0 * math.pi * torch.rand(153, generator=g)
    local = local_quat_from_hinges(0.25 * torch.sin(2.0 * math.pi * freq * time + phase))
    root_pos = torch.cat([0.4 * time, 0.1 + 0.05 * time, 0.9 + 0.02 * torch.sin(6.0 * time)], -1)
    root_quat = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]).expand(t, 3), 0.3 + 0.5 * time[:, 0])
    body_pos, body_quat = forward_kinematics(root_pos, root_quat, local, generic_offsets())
    obj_pos, obj_quat = torch.tensor([[0.8, 0.2, 0.4]]).repeat(t, 1), torch.tensor([[0.0, 0.0, 0.0, 1.0]]).repeat(t, 1)
    return HoiClip("sub1_box_000", "sub1", "box", root_pos, root_quat, rotvec_from_local_quat(local), body_pos,
                   body_quat, obj_pos, obj_quat, torch.zeros(t), torch.zeros(t, 52))


@pytest.fixture(scope="module")
def pushing_clip(g1_assets, mini_g1_assets, request):
    """40 frames of a human clip: for the mini G1 :func:`synthetic_human_clip`, for the real G1 the OMOMO clip
    sub2_largetable_000 (pushing a table)."""
    from dreamwarp.data.dataset import load_clips

    if g1_assets == mini_g1_assets:
        return synthetic_human_clip(40)
    return _short(load_clips(request.getfixturevalue("omomo_dir") / "sub2_largetable_000.pt").clips[0], 40)


def test_limb_targets_keep_the_human_direction_and_the_robot_length(g1, pushing_clip):
    cfg = MotionIKConfig()
    fk = TreeFK(g1)
    root, tgt = key_targets(g1, fk, pushing_clip, cfg)
    assert tgt.shape == (40, len(g1.key_body_ids), 3)
    zero = {n: t[:3, 3] for n, t in link_transforms(fk.links, fk.joints, {}).items()}
    names = [g1.bodies[b].name for b in g1.key_body_ids]
    tree = key_tree(g1)
    for k, p in ((names.index("left_elbow_link"), names.index("left_shoulder_yaw_link")),
                 (names.index("right_knee_link"), names.index("right_hip_yaw_link"))):
        assert tree[k] == p
        seg = tgt[:, k] - tgt[:, p]
        length = np.linalg.norm(zero[names[k]] - zero[names[p]])
        assert torch.allclose(seg.norm(dim=-1), torch.full((40,), float(length)), atol=1e-5)
        human = (pushing_clip.body_pos[:, g1.clip_body_ids[g1.key_body_ids[k]]]
                 - pushing_clip.body_pos[:, g1.clip_body_ids[g1.key_body_ids[p]]])
        assert torch.nn.functional.cosine_similarity(seg, human, dim=-1).min() > 0.9999
    # the root: xy as the env's G1 reference (x 0.75), z x the standing-height ratio
    assert torch.allclose(root[:, :2], pushing_clip.root_pos[:, :2] * 0.75)
    assert float(root[0, 2]) == pytest.approx(g1.init_root_height, abs=1e-5)


def test_ik_recovers_a_motion_made_by_the_fk(g1):
    """Targets from the FK of a smooth motion inside the limits: the IK finds key bodies within 1.5 cm of them."""
    t_n = 12
    fk = TreeFK(g1)
    init = torch.tensor(g1.init_dof)
    lo, hi = g1.dof_limits()
    phase = torch.linspace(0.0, 1.0, t_n)[:, None]
    q_true = torch.maximum(torch.minimum(init + 0.25 * torch.sin(3.0 * phase + torch.arange(g1.num_dofs) * 0.7), hi), lo)
    root = torch.tensor([0.3, -0.2, g1.init_root_height]) + phase * torch.tensor([0.2, 0.1, 0.0])
    quat = quat_from_rotvec(phase * torch.tensor([0.0, 0.0, 0.6]))
    targets = fk(root, quat, q_true)[0][:, list(g1.key_body_ids)]
    cfg = dataclasses.replace(MotionIKConfig(), iterations=250, ground_weight=0.0, fingertip_weight=1.0)
    root_pos, root_quat, q, kp, info = solve_ik(g1, fk, root + 0.03, quat, targets, cfg)
    assert (q >= lo - 1e-6).all() and (q <= hi + 1e-6).all()
    assert info["fit_cm"] < 1.5, info
    assert torch.allclose(kp, fk(root_pos, root_quat, q)[0][:, list(g1.key_body_ids)], atol=1e-5)


def test_retarget_a_pushing_clip(g1, pushing_clip):
    """sub2_largetable_000 (pushing a table), 40 frames: key bodies within a few cm of the targets, hinges in their
    limits, the feet on the ground, smooth hinge motion (measured: fit 3.0 cm at 400 iterations on 153 frames)."""
    m = retarget_clip(g1, pushing_clip, dataclasses.replace(MotionIKConfig(), iterations=200))
    lo, hi = g1.dof_limits()
    assert m.joint_q.shape == (40, g1.num_dofs) and m.root_quat.shape == (40, 4)
    assert (m.joint_q >= lo - 1e-6).all() and (m.joint_q <= hi + 1e-6).all()
    assert m.info["fit_cm"] < 5.0, m.info
    assert m.info["min_ankle_z_m"] > m.info["foot_height_m"] - 0.02
    assert float((m.joint_q[1:] - m.joint_q[:-1]).abs().max()) < 0.3  # rad per frame: no jumps
    lin, ang, qd = m.velocities()
    assert lin.shape == (40, 3) and ang.shape == (40, 3) and qd.shape == (40, g1.num_dofs)
    assert torch.allclose(lin[0], (m.root_pos[1] - m.root_pos[0]) * 30.0)


def test_clips_retargeted_together_match_each_alone(g1, pushing_clip):
    """One IK solve of two clips (concatenated, no smoothness across the seam) gives each the motion it gets alone."""
    from dreamwarp.assets.motion_ik import retarget_clips

    a, b = _short(pushing_clip, 10), dataclasses.replace(_short(pushing_clip, 25), name="b")
    b = dataclasses.replace(b, **{f.name: getattr(b, f.name)[12:] for f in dataclasses.fields(b)
                                  if isinstance(getattr(b, f.name), torch.Tensor)})  # frames 12-24: another pose
    cfg = dataclasses.replace(MotionIKConfig(), iterations=120)
    both = retarget_clips(g1, [a, b], cfg)
    assert [m.name for m in both] == [a.name, "b"] and [m.joint_q.shape[0] for m in both] == [10, 13]
    for alone, together in zip((retarget_clip(g1, a, cfg), retarget_clip(g1, b, cfg)), both, strict=True):
        assert (together.key_pos - alone.key_pos).norm(dim=-1).max() < 0.01  # m: Adam's path differs slightly
        assert together.info["fit_cm"] == pytest.approx(alone.info["fit_cm"], abs=0.3)
