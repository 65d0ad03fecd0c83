# SPDX-License-Identifier: MIT
"""Quaternion and rotation helpers in torch.

Convention everywhere in dreamwarp: quaternions are ``xyzw`` (the clip data, Isaac Gym, Warp and
Newton all use it). Shapes: ``[..., 4]`` quaternions, ``[..., 3]`` vectors / rotation vectors,
``[..., 3, 3]`` matrices; every function broadcasts over leading dimensions.
"""

from __future__ import annotations

import torch

_EPS = 1e-9


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion [..., 4]."""
    return q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    """Conjugate (= inverse of a unit quaternion) [..., 4]."""
    return torch.cat([-q[..., :3], q[..., 3:]], dim=-1)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b (apply b first, then a) [..., 4]."""
    ax, ay, az, aw = a.unbind(-1)
    bx, by, bz, bw = b.unbind(-1)
    return torch.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        dim=-1,
    )


def quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4]."""
    xyz = q[..., :3]
    w = q[..., 3:]
    t = 2.0 * torch.linalg.cross(xyz, v)
    return v + w * t + torch.linalg.cross(xyz, t)


def quat_apply_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v [..., 3] by the inverse of unit quaternions q [..., 4]."""
    return quat_apply(quat_conjugate(q), v)


def quat_from_axis_angle(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Quaternion [..., 4] from unit axes [..., 3] and angles [...]."""
    half = 0.5 * angle
    return torch.cat([axis * torch.sin(half)[..., None], torch.cos(half)[..., None]], dim=-1)


def quat_from_rotvec(r: torch.Tensor) -> torch.Tensor:
    """Exponential map: rotation vector [..., 3] -> unit quaternion [..., 4]."""
    angle = r.norm(dim=-1)
    half = 0.5 * angle
    # sin(half)/angle with its series for small angles
    small = angle < 1e-6
    k = torch.where(small, 0.5 - angle * angle / 48.0, torch.sin(half) / angle.clamp_min(1e-12))
    return torch.cat([r * k[..., None], torch.cos(half)[..., None]], dim=-1)


def quat_to_rotvec(q: torch.Tensor) -> torch.Tensor:
    """Logarithm map: unit quaternion [..., 4] -> rotation vector [..., 3] with angle in [0, pi]."""
    q = torch.where(q[..., 3:] < 0, -q, q)  # shortest rotation
    xyz = q[..., :3]
    s = xyz.norm(dim=-1)
    angle = 2.0 * torch.atan2(s, q[..., 3])
    small = s < 1e-7
    k = torch.where(small, 2.0 / q[..., 3].clamp_min(1e-12), angle / s.clamp_min(1e-12))
    return xyz * k[..., None]


def quat_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation angle in [0, pi] of unit quaternions [..., 4] -> [...]."""
    return 2.0 * torch.atan2(q[..., :3].norm(dim=-1), q[..., 3].abs())


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion [..., 4] -> rotation matrix [..., 3, 3]."""
    x, y, z, w = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Rotation matrix [..., 3, 3] -> unit quaternion [..., 4] (w >= 0), numerically robust."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # four candidate magnitudes, pick the largest per element (Shepperd's method)
    t = torch.stack(
        [1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22], dim=-1
    )
    best = t.argmax(dim=-1, keepdim=True)
    r = torch.sqrt(t.clamp_min(1e-12))
    cands = torch.stack(
        [
            torch.stack([r[..., 0] ** 2, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], -1)
            / (2 * r[..., 0:1]),
            torch.stack([m[..., 0, 1] + m[..., 1, 0], r[..., 1] ** 2, m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], -1)
            / (2 * r[..., 1:2]),
            torch.stack([m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], r[..., 2] ** 2, m[..., 1, 0] - m[..., 0, 1]], -1)
            / (2 * r[..., 2:3]),
            torch.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1], r[..., 3] ** 2], -1)
            / (2 * r[..., 3:4]),
        ],
        dim=-2,
    )
    q = torch.gather(cands, -2, best[..., None].expand(best.shape[:-1] + (1, 4))).squeeze(-2)
    q = torch.where(q[..., 3:] < 0, -q, q)
    return quat_normalize(q)


def quat_from_euler_xyz(angles: torch.Tensor) -> torch.Tensor:
    """Intrinsic x-y-z Euler angles [..., 3] -> quaternion [..., 4]: R = Rx(a) Ry(b) Rz(c).

    This is how three sequential hinges with axes x, y, z (MJCF body order, Newton's D6 with
    angular axes x, y, z) compose.
    """
    zero = torch.zeros_like(angles[..., 0])
    one = torch.ones_like(zero)
    ex = torch.stack([one, zero, zero], -1)
    ey = torch.stack([zero, one, zero], -1)
    ez = torch.stack([zero, zero, one], -1)
    qx = quat_from_axis_angle(ex, angles[..., 0])
    qy = quat_from_axis_angle(ey, angles[..., 1])
    qz = quat_from_axis_angle(ez, angles[..., 2])
    return quat_mul(quat_mul(qx, qy), qz)


def quat_to_euler_xyz(q: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`quat_from_euler_xyz`: quaternion [..., 4] -> angles [..., 3].

    R = Rx(a) Ry(b) Rz(c) has R[0,2] = sin b, R[1,2] = -sin a cos b, R[2,2] = cos a cos b,
    R[0,1] = -cos b sin c, R[0,0] = cos b cos c. b lies in [-pi/2, pi/2]; a, c in (-pi, pi].
    """
    m = quat_to_matrix(quat_normalize(q))
    sb = m[..., 0, 2].clamp(-1.0, 1.0)
    b = torch.asin(sb)
    a = torch.atan2(-m[..., 1, 2], m[..., 2, 2])
    c = torch.atan2(-m[..., 0, 1], m[..., 0, 0])
    # gimbal lock (|cos b| ~ 0): put the whole residual rotation into a, c = 0
    lock = (1.0 - sb.abs()) < 1e-7
    a_lock = torch.atan2(m[..., 2, 1], m[..., 1, 1])
    a = torch.where(lock, a_lock, a)
    c = torch.where(lock, torch.zeros_like(c), c)
    return torch.stack([a, b, c], dim=-1)


def unit_axis(q: torch.Tensor, axis: int) -> torch.Tensor:
    """World axis ``axis`` (0 x, 1 y, 2 z) as [..., 3] vectors for every quaternion of q [..., 4].

    Written with ``fill_`` on a view: ``t[..., i] = 1.0`` would copy a host scalar to the device
    (a synchronising call on a GPU)."""
    e = torch.zeros(q.shape[:-1] + (3,), dtype=q.dtype, device=q.device)
    e.select(-1, axis).fill_(1.0)
    return e


def heading_angle(q: torch.Tensor) -> torch.Tensor:
    """Yaw of the rotated x axis about world z, [..., 4] -> [...]."""
    fx = quat_apply(q, unit_axis(q, 0))
    return torch.atan2(fx[..., 1], fx[..., 0])


def heading_quat_inverse(q: torch.Tensor) -> torch.Tensor:
    """Quaternion [..., 4] removing the heading (yaw) of q: the heading frame's inverse."""
    yaw = heading_angle(q)
    return quat_from_axis_angle(unit_axis(q, 2), -yaw)


def quat_to_tan_norm(q: torch.Tensor) -> torch.Tensor:
    """6-D rotation encoding [..., 6]: the rotated x axis and the rotated z axis."""
    return torch.cat([quat_apply(q, unit_axis(q, 0)), quat_apply(q, unit_axis(q, 2))], dim=-1)
