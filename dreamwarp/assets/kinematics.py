# SPDX-License-Identifier: MIT
"""Forward kinematics of a humanoid (a :class:`dreamwarp.assets.robot.RobotSpec` tree; the default robot's
when none is given) and the conversion between joint representations.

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
from collections.abc import Sequence

import torch

from dreamwarp.assets.robot import HINGE_AXES, default_robot
from dreamwarp.rotations import (
    quat_apply,
    quat_conjugate,
    quat_from_euler_xyz,
    quat_from_rotvec,
    quat_mul,
    quat_to_euler_xyz,
    quat_to_rotvec,
)


def _parents(parents: Sequence[int] | None) -> tuple[int, ...]:
    return tuple(default_robot().parents if parents is None else parents)


def forward_kinematics(
    root_pos: torch.Tensor, root_quat: torch.Tensor, local_quat: torch.Tensor, offsets: torch.Tensor,
    parents: Sequence[int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Body world poses from the root pose and local joint rotations.

    root_pos [..., 3], root_quat [..., 4], local_quat [..., B - 1, 4], offsets [B, 3] or [..., B, 3]
    (joint positions in the parent frame); parents: the robot's parent indices (default robot's).
    Returns body_pos [..., B, 3], body_quat [..., B, 4] (B = 52 for SMPL-X).
    """
    parents = _parents(parents)
    nb = len(parents)
    lead = root_pos.shape[:-1]
    offsets = offsets.expand(lead + (nb, 3))
    pos = [root_pos]
    quat = [root_quat]
    for b in range(1, nb):
        p = parents[b]
        qp = quat[p]
        pos.append(pos[p] + quat_apply(qp, offsets[..., b, :]))
        quat.append(quat_mul(qp, local_quat[..., b - 1, :]))
    return torch.stack(pos, dim=-2), torch.stack(quat, dim=-2)


def local_quat_from_body_quat(body_quat: torch.Tensor, parents: Sequence[int] | None = None) -> torch.Tensor:
    """Local joint rotations inv(q_parent) * q_child, [..., B, 4] -> [..., B - 1, 4]."""
    parents = torch.tensor(_parents(parents)[1:], device=body_quat.device)
    qp = body_quat[..., parents, :]
    return quat_mul(quat_conjugate(qp), body_quat[..., 1:, :])


def local_quat_from_rotvec(dof_rotvec: torch.Tensor) -> torch.Tensor:
    """Exact local rotations from the clip's DoF columns, [..., 3 J] -> [..., J, 4] (J = 51 joints for SMPL-X)."""
    return quat_from_rotvec(dof_rotvec.reshape(dof_rotvec.shape[:-1] + (-1, 3)))


def local_quat_from_hinges(joint_coords: torch.Tensor) -> torch.Tensor:
    """Rotations of three x, y, z hinges per joint, [..., 3 J] -> [..., J, 4]."""
    return quat_from_euler_xyz(joint_coords.reshape(joint_coords.shape[:-1] + (-1, len(HINGE_AXES))))


def hinges_from_local_quat(local_quat: torch.Tensor) -> torch.Tensor:
    """Hinge angles (x, y, z per joint) reproducing local rotations, [..., 51, 4] -> [..., 153]."""
    return quat_to_euler_xyz(local_quat).flatten(-2)


def joint_coords_from_body_quat(body_quat: torch.Tensor, parents: Sequence[int] | None = None) -> torch.Tensor:
    """The humanoid's joint coordinates from world body rotations, [..., B, 4] -> [..., 3 (B - 1)]."""
    return hinges_from_local_quat(local_quat_from_body_quat(body_quat, parents))


def rotvec_from_local_quat(local_quat: torch.Tensor) -> torch.Tensor:
    """The clip's DoF columns from local rotations, [..., 51, 4] -> [..., 153]."""
    return quat_to_rotvec(local_quat).flatten(-2)


def hinges_from_rotvec(dof_rotvec: torch.Tensor) -> torch.Tensor:
    """The humanoid's hinge angles reproducing the clip's DoF columns exactly, [..., 3 J] -> [..., 3 J]
    (y in [-pi/2, pi/2], x, z in (-pi, pi]; J = 51 for SMPL-X)."""
    return hinges_from_local_quat(local_quat_from_rotvec(dof_rotvec))


def rotvec_from_hinges(joint_coords: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`hinges_from_rotvec`: the clip's DoF columns (rotation vectors, angle in [0, pi])
    of the local rotations Rx Ry Rz of the simulator's hinge angles, [..., 3 J] -> [..., 3 J]. Exact for
    any hinge angles (a hinge beyond the canonical Euler range gives the same rotation, so the same vector)."""
    return rotvec_from_local_quat(local_quat_from_hinges(joint_coords))


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(x + math.pi, 2.0 * math.pi) - math.pi


def unwrap_angles(x: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """Remove 2*pi jumps along ``dim`` (as numpy.unwrap), so finite differences stay small."""
    d = torch.diff(x, dim=dim)
    corr = torch.cumsum(wrap_angle(d) - d, dim=dim)
    first = x.narrow(dim, 0, 1)
    return torch.cat([first, x.narrow(dim, 1, x.shape[dim] - 1) + corr], dim=dim)
