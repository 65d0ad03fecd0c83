# SPDX-License-Identifier: MIT
"""The simulator's hinge angles back to the clip's rotation-vector columns (``rotvec_from_hinges``) and the
forward conversion (``hinges_from_rotvec``): against scipy in float64, and round trips both ways."""

import math

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dreamwarp.assets import kinematics as K

J = 51  # SMPL-X joints


def _random_rotvecs(n: int, seed: int, max_angle: float) -> torch.Tensor:
    """[n, 153] float64 rotation vectors: uniform axes, angles uniform in [0, max_angle]."""
    g = torch.Generator().manual_seed(seed)
    axis = torch.randn(n, J, 3, generator=g, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    angle = torch.rand(n, J, 1, generator=g, dtype=torch.float64) * max_angle
    return (axis * angle).reshape(n, 3 * J)


def _scipy_rotvec_from_hinges(h: np.ndarray) -> np.ndarray:
    """float64 reference: intrinsic x-y-z Euler angles (R = Rx Ry Rz) -> rotation vectors, [n, 153]."""
    return Rotation.from_euler("XYZ", h.reshape(-1, 3)).as_rotvec().reshape(h.shape)


def _same_rotation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle (rad) between the rotations of two rotation-vector arrays [..., 153] -> [..., 51]."""
    ra = Rotation.from_rotvec(a.reshape(-1, 3).double().numpy())
    rb = Rotation.from_rotvec(b.reshape(-1, 3).double().numpy())
    return torch.from_numpy((ra.inv() * rb).magnitude()).reshape(a.shape[:-1] + (J,))


def test_rotvec_from_hinges_matches_scipy_float64():
    """Any hinge angles in the joint range [-pi, pi] (also beyond the canonical |y| <= pi/2) give the
    rotation vector of Rx Ry Rz, to float32 precision of the float64 reference."""
    g = torch.Generator().manual_seed(0)
    h = (torch.rand(64, 3 * J, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
    ref = torch.from_numpy(_scipy_rotvec_from_hinges(h.numpy()))
    got32 = K.rotvec_from_hinges(h.float())
    got64 = K.rotvec_from_hinges(h)
    assert got32.dtype == torch.float32 and got32.shape == (64, 3 * J)
    assert _same_rotation(got32, ref).max() < 2e-5
    assert _same_rotation(got64, ref).max() < 1e-9
    # the vector itself (not only its rotation), away from angle pi where v and -v are the same rotation
    away = (ref.reshape(64, J, 3).norm(dim=-1) < math.pi - 1e-3).repeat_interleave(3, dim=1)
    assert (got32.double() - ref)[away].abs().max() < 2e-5
    assert (got64 - ref)[away].abs().max() < 1e-9
    assert got32.reshape(64, J, 3).norm(dim=-1).max() <= math.pi + 1e-5  # canonical: angle in [0, pi]


def test_hinges_from_rotvec_matches_scipy_float64():
    r = _random_rotvecs(32, 1, math.pi)
    ref = Rotation.from_rotvec(r.reshape(-1, 3).numpy()).as_euler("XYZ").reshape(32, 3 * J)
    got = K.hinges_from_rotvec(r.float()).double().numpy()
    # compare as rotations (Euler angles are not unique at |y| = pi/2) and as angles where y is clear of it
    assert _same_rotation(torch.from_numpy(_scipy_rotvec_from_hinges(got)), r).max() < 2e-5
    clear = np.repeat(np.abs(ref.reshape(32, J, 3)[..., 1]) < math.pi / 2 - 0.05, 3, axis=1)
    assert np.abs(got - ref)[clear].max() < 5e-5


def test_round_trip_rotvec_hinges_rotvec():
    """Clip columns -> hinges (what the simulator is given) -> clip columns reproduces the columns."""
    r = _random_rotvecs(64, 2, math.pi - 1e-2)
    back = K.rotvec_from_hinges(K.hinges_from_rotvec(r.float()))
    assert (back.double() - r).abs().max() < 3e-5
    back64 = K.rotvec_from_hinges(K.hinges_from_rotvec(r))
    assert (back64 - r).abs().max() < 1e-10


def test_round_trip_hinges_rotvec_hinges_canonical():
    """Hinges in the canonical Euler range (|y| < pi/2) -> rotation vectors -> the same hinges."""
    g = torch.Generator().manual_seed(3)
    u = torch.rand(64, J, 3, generator=g, dtype=torch.float64) * 2 - 1
    h = torch.stack([u[..., 0] * (math.pi - 1e-2), u[..., 1] * (math.pi / 2 - 0.05), u[..., 2] * (math.pi - 1e-2)], -1).reshape(64, 3 * J)
    assert (K.hinges_from_rotvec(K.rotvec_from_hinges(h.float())).double() - h).abs().max() < 5e-5
    assert (K.hinges_from_rotvec(K.rotvec_from_hinges(h)) - h).abs().max() < 1e-9


def test_gimbal_lock_and_identity():
    """|y| = pi/2 exactly and zero angles: the inverse keeps the rotation, zero stays zero. The round trip
    through the forward conversion is exact in float64; in float32 the forward one (quat_to_euler_xyz's
    asin of R[0, 2]) loses up to ~4e-4 rad within ~1e-3 rad of the lock, which the bound below records."""
    h = torch.tensor([[0.3, math.pi / 2, -0.4], [-1.0, -math.pi / 2, 2.0], [0.0, 0.0, 0.0]], dtype=torch.float64).reshape(1, 9)
    h = torch.cat([h, torch.zeros(1, 3 * J - 9, dtype=torch.float64)], dim=1)
    ref = torch.from_numpy(_scipy_rotvec_from_hinges(h.numpy()))
    r32 = K.rotvec_from_hinges(h.float())
    assert _same_rotation(r32, ref).max() < 2e-5
    assert torch.equal(r32[0, 6:], torch.zeros(3 * J - 6))
    assert _same_rotation(K.rotvec_from_hinges(K.hinges_from_rotvec(ref)), ref).max() < 1e-7
    assert _same_rotation(K.rotvec_from_hinges(K.hinges_from_rotvec(ref.float())), ref).max() < 1e-3
