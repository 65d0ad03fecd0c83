# SPDX-License-Identifier: MIT
"""MotionLibrary: padding, batched lookup with offsets, finite-difference velocities, point clouds."""

import pytest
import torch

from dreamwarp.assets.kinematics import forward_kinematics, local_quat_from_hinges
from dreamwarp.data.clip import HoiClip
from dreamwarp.data.dataset import load_clips
from dreamwarp.data.motion_library import MotionLibrary, angular_velocity
from dreamwarp.rotations import quat_apply, quat_from_axis_angle


def _clip(name: str, t: int, speed: float, yaw_rate: float) -> HoiClip:
    """A hand-made clip: pelvis translating along x at ``speed`` m/s, turning at ``yaw_rate`` rad/s."""
    time = torch.arange(t, dtype=torch.float32) / 30.0
    root_pos = torch.stack([speed * time, torch.zeros(t), torch.full((t,), 0.9)], -1)
    root_quat = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]).expand(t, 3), yaw_rate * time)
    joint = torch.zeros(t, 153)
    joint[:, 3 * 2] = 0.5 * torch.sin(time)  # L_Knee_x
    body_pos, body_quat = forward_kinematics(root_pos, root_quat, local_quat_from_hinges(joint), torch.zeros(52, 3) + 0.01)
    return HoiClip(name, "sub0", "box", root_pos, root_quat, joint, body_pos, body_quat,
                   torch.tensor([1.0, 0.0, 0.15]).expand(t, 3).clone(), torch.tensor([0, 0, 0, 1.0]).expand(t, 4).clone(),
                   torch.zeros(t), torch.zeros(t, 52))


def test_lookup_offsets_clamp_and_velocities():
    a, b = _clip("sub0_box_000", 20, 1.5, 0.0), _clip("sub0_box_001", 12, 0.0, 0.9)
    ml = MotionLibrary([a, b])
    assert ml.data["root_pos"].shape == (2, 20, 3)
    ref = ml.reference(torch.tensor([0, 1, 1]), torch.tensor([3, 5, 11]), offsets=(0, 1, 16))
    assert ref.body_pos.shape == (3, 3, 52, 3) and ref.joint_q.shape == (3, 3, 153)
    assert ref.frame.tolist() == [[3, 4, 19], [5, 6, 11], [11, 11, 11]]  # clamped to L-1
    assert torch.allclose(ref.root_pos[0, 0], a.root_pos[3])
    assert torch.allclose(ref.root_lin_vel[0, 0], torch.tensor([1.5, 0.0, 0.0]), atol=1e-4)
    assert torch.allclose(ref.root_ang_vel[1, 0], torch.tensor([0.0, 0.0, 0.9]), atol=1e-4)
    # joint coordinates are the hinge angles that generated the clip
    assert torch.allclose(ref.joint_q[0, 0, 6], a.dof_rotvec[3, 6], atol=1e-5)
    expected_qd = (a.dof_rotvec[4, 6] - a.dof_rotvec[3, 6]) * 30
    assert torch.allclose(ref.joint_qd[0, 1, 6], expected_qd, atol=1e-3)
    # frame 0 has zero velocity by default (docs/task.md#motion-library) and v[1] with first_frame_velocity="next"
    r0 = ml.reference(torch.tensor([0]), torch.tensor([0]))
    assert torch.all(r0.root_lin_vel == 0)
    ml2 = MotionLibrary([a], first_frame_velocity="next")
    assert torch.allclose(ml2.reference(torch.tensor([0]), torch.tensor([0])).root_lin_vel[0, 0], torch.tensor([1.5, 0, 0]), atol=1e-4)


def test_angular_velocity_is_world_frame():
    t = torch.arange(5, dtype=torch.float32) / 30.0
    tilt = quat_from_axis_angle(torch.tensor([1.0, 0.0, 0.0]), torch.tensor(0.7))
    spin = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]).expand(5, 3), 2.0 * t)
    from dreamwarp.rotations import quat_mul

    w = angular_velocity(quat_mul(spin, tilt.expand(5, 4)), 30.0)  # spinning about world z
    assert torch.allclose(w[1:], torch.tensor([0.0, 0.0, 2.0]).expand(4, 3), atol=1e-4)


def test_object_points_world_on_default_data():
    ml = MotionLibrary(load_clips(None).clips)
    assert ml.object_points.shape[1:] == (1024, 3)
    ids = torch.zeros(2, dtype=torch.long)
    pos = torch.tensor([[1.0, 2.0, 0.5], [0.0, 0.0, 0.0]])
    quat = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]).expand(2, 3), torch.tensor([0.5, 0.0]))
    pts = ml.object_points_world(ids, pos, quat)
    local = ml.object_points[ml.clip_object[0]]
    assert torch.allclose(pts[0], pos[0] + quat_apply(quat[0].expand(1024, 4), local), atol=1e-6)


@pytest.mark.slow
def test_real_library(omomo_dir, assets_dir):
    clips = load_clips(omomo_dir).clips
    ml = MotionLibrary(clips, assets_dir=assets_dir)
    assert ml.object_names == ["largebox", "largetable", "plasticbox", "smallbox", "suitcase", "woodchair"]
    assert ml.subject_offsets.shape == (2, 52, 3)
    i = ml.names.index("sub2_largetable_000")
    ref = ml.reference(torch.tensor([i]), torch.tensor([10]), offsets=(0,))
    assert torch.allclose(ref.body_pos[0, 0], clips[i].body_pos[10])
    assert int(ml.lengths[i]) == clips[i].num_frames
