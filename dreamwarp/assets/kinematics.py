# SPDX-License-Identifier: MIT
"""Forward kinematics of the SMPL-X humanoid and the conversion between joint representations.

Three representations of a joint's local (parent -> child) rotation appear in this project:

* the clip's DoF columns: a rotation vector (exp-map) per joint, [..., 51, 3] (docs/task.md#clip-format);
* the humanoid's joint coordinates: three hinge angles about x, y, z composing as
  R = Rx(a) Ry(b) Rz(c) (intrinsic x-y-z Euler angles; what Newton's D6 and MuJoCo's hinge chain
  do), [..., 153];
* a quaternion per joint, [..., 51, 4].

Feeding rotation vectors straight into the hinges (what InterMimic does) is only approximate;
:func:`joint_coords_from_body_quat` gives the exact hinge angles from the clip's body rotations.
"""

from __future__ import annotations

import math

import torch

from dreamwarp.assets.smplx import NUM_BODIES, NUM_JOINTS, PARENTS
from dreamwarp.rotations import (
    quat_apply,
    quat_conjugate,
    quat_from_euler_xyz,
    quat_from_rotvec,
    quat_mul,
    quat_to_euler_xyz,
    quat_to_rotvec,
)


def forward_kinematics(
    root_pos: torch.Tensor, root_quat: torch.Tensor, local_quat: torch.Tensor, offsets: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Body world poses from the root pose and local joint rotations.

    root_pos [..., 3], root_quat [..., 4], local_quat [..., 51, 4], offsets [52, 3] or [..., 52, 3]
    (joint positions in the parent frame). Returns body_pos [..., 52, 3], body_quat [..., 52, 4].
    """
    lead = root_pos.shape[:-1]
    offsets = offsets.expand(lead + (NUM_BODIES, 3))
    pos = [root_pos]
    quat = [root_quat]
    for b in range(1, NUM_BODIES):
        p = PARENTS[b]
        qp = quat[p]
        pos.append(pos[p] + quat_apply(qp, offsets[..., b, :]))
        quat.append(quat_mul(qp, local_quat[..., b - 1, :]))
    return torch.stack(pos, dim=-2), torch.stack(quat, dim=-2)


def local_quat_from_body_quat(body_quat: torch.Tensor) -> torch.Tensor:
    """Local joint rotations inv(q_parent) * q_child, [..., 52, 4] -> [..., 51, 4]."""
    parents = torch.tensor(PARENTS[1:], device=body_quat.device)
    qp = body_quat[..., parents, :]
    return quat_mul(quat_conjugate(qp), body_quat[..., 1:, :])


def local_quat_from_rotvec(dof_rotvec: torch.Tensor) -> torch.Tensor:
    """Exact local rotations from the clip's DoF columns, [..., 153] -> [..., 51, 4]."""
    return quat_from_rotvec(dof_rotvec.reshape(dof_rotvec.shape[:-1] + (NUM_JOINTS, 3)))


def local_quat_from_hinges(joint_coords: torch.Tensor) -> torch.Tensor:
    """Rotations of three x, y, z hinges per joint, [..., 153] -> [..., 51, 4]."""
    return quat_from_euler_xyz(joint_coords.reshape(joint_coords.shape[:-1] + (NUM_JOINTS, 3)))


def hinges_from_local_quat(local_quat: torch.Tensor) -> torch.Tensor:
    """Hinge angles (x, y, z per joint) reproducing local rotations, [..., 51, 4] -> [..., 153]."""
    return quat_to_euler_xyz(local_quat).flatten(-2)


def joint_coords_from_body_quat(body_quat: torch.Tensor) -> torch.Tensor:
    """The humanoid's joint coordinates from world body rotations, [..., 52, 4] -> [..., 153]."""
    return hinges_from_local_quat(local_quat_from_body_quat(body_quat))


def rotvec_from_local_quat(local_quat: torch.Tensor) -> torch.Tensor:
    """The clip's DoF columns from local rotations, [..., 51, 4] -> [..., 153]."""
    return quat_to_rotvec(local_quat).flatten(-2)


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(x + math.pi, 2.0 * math.pi) - math.pi


def unwrap_angles(x: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """Remove 2*pi jumps along ``dim`` (as numpy.unwrap), so finite differences stay small."""
    d = torch.diff(x, dim=dim)
    corr = torch.cumsum(wrap_angle(d) - d, dim=dim)
    first = x.narrow(dim, 0, 1)
    return torch.cat([first, x.narrow(dim, 1, x.shape[dim] - 1) + corr], dim=dim)
