# SPDX-License-Identifier: MIT
"""Quaternion helpers against scipy's Rotation (an independent implementation, also xyzw)."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamwarp import rotations as R


@pytest.fixture
def quats() -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    return R.quat_normalize(torch.randn(256, 4, generator=g, dtype=torch.float64))


def test_mul_apply_matrix_match_scipy(quats):
    a, b = quats[:128], quats[128:]
    ra, rb = Rotation.from_quat(a.numpy()), Rotation.from_quat(b.numpy())
    ab = R.quat_mul(a, b).numpy()
    ref = (ra * rb).as_quat()
    assert np.allclose(np.abs((ab * ref).sum(-1)), 1.0, atol=1e-12)  # same rotation up to sign
    v = torch.randn(128, 3, dtype=torch.float64)
    assert np.allclose(R.quat_apply(a, v).numpy(), ra.apply(v.numpy()), atol=1e-12)
    assert np.allclose(R.quat_apply_inverse(a, v).numpy(), ra.inv().apply(v.numpy()), atol=1e-12)
    assert np.allclose(R.quat_to_matrix(a).numpy(), ra.as_matrix(), atol=1e-12)
    back = R.matrix_to_quat(R.quat_to_matrix(a))
    assert torch.allclose((back * a).sum(-1).abs(), torch.ones(128, dtype=torch.float64), atol=1e-10)


def test_rotvec_round_trip_and_scipy(quats):
    rv = R.quat_to_rotvec(quats)
    ref = Rotation.from_quat(quats.numpy()).as_rotvec()
    assert np.allclose(rv.numpy(), ref, atol=1e-10)
    q2 = R.quat_from_rotvec(rv)
    assert torch.allclose((q2 * quats).sum(-1).abs(), torch.ones(256, dtype=torch.float64), atol=1e-12)
    tiny = torch.tensor([[1e-9, -2e-9, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    assert torch.allclose(R.quat_to_rotvec(R.quat_from_rotvec(tiny)), tiny, atol=1e-15)


def test_euler_xyz_is_intrinsic_and_inverts(quats):
    ang = R.quat_to_euler_xyz(quats)
    # scipy: upper-case "XYZ" = intrinsic rotations, R = Rx(a) Ry(b) Rz(c)
    ref = Rotation.from_euler("XYZ", ang.numpy())
    assert np.allclose(np.abs((ref.as_quat() * quats.numpy()).sum(-1)), 1.0, atol=1e-10)
    assert torch.allclose(R.quat_from_euler_xyz(ang).abs(), torch.as_tensor(ref.as_quat()).abs(), atol=1e-10)
    assert (ang[:, 1].abs() <= math.pi / 2 + 1e-12).all()


def test_euler_gimbal_lock_still_reproduces_rotation():
    ang = torch.tensor([[0.3, math.pi / 2, -0.2], [1.0, -math.pi / 2, 0.5]], dtype=torch.float64)
    q = R.quat_from_euler_xyz(ang)
    back = R.quat_from_euler_xyz(R.quat_to_euler_xyz(q))
    assert torch.allclose((back * q).sum(-1).abs(), torch.ones(2, dtype=torch.float64), atol=1e-6)


def test_heading_and_tan_norm():
    yaw = torch.tensor([0.0, 0.5, -2.0, 3.0], dtype=torch.float64)
    pitch = torch.tensor([0.2, -0.3, 0.1, 0.0], dtype=torch.float64)
    q = torch.as_tensor(Rotation.from_euler("ZY", torch.stack([yaw, pitch], -1).numpy()).as_quat())
    assert torch.allclose(R.heading_angle(q), yaw, atol=1e-12)
    local = R.quat_mul(R.heading_quat_inverse(q), q)
    assert torch.allclose(R.heading_angle(local), torch.zeros(4, dtype=torch.float64), atol=1e-12)
    tn = R.quat_to_tan_norm(q)
    m = Rotation.from_quat(q.numpy()).as_matrix()
    assert np.allclose(tn[:, :3].numpy(), m[:, :, 0]) and np.allclose(tn[:, 3:].numpy(), m[:, :, 2])
    assert torch.allclose(R.quat_angle(R.quat_from_rotvec(torch.tensor([[0.0, 0.0, 2.5]]))), torch.tensor([2.5]))
