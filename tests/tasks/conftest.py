# SPDX-License-Identifier: MIT
"""Hand-made BodyState factories for the task-term tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from dreamwarp.rotations import quat_apply, quat_from_axis_angle, quat_mul, quat_normalize
from dreamwarp.tasks.state_types import BodyState


def random_state(n: int, seed: int = 0, batch: tuple[int, ...] = ()) -> BodyState:
    """A random but well-formed state of batch shape [n, *batch]."""
    g = torch.Generator().manual_seed(seed)
    shape = (n,) + batch

    def r(*tail: int, scale: float = 1.0) -> torch.Tensor:
        return torch.randn(shape + tail, generator=g) * scale

    body_pos = r(52, 3, scale=0.5)
    body_pos[..., 2] += 1.0
    body_quat = quat_normalize(r(52, 4))
    s = BodyState(
        root_pos=body_pos[..., 0, :].clone(),
        root_quat=body_quat[..., 0, :].clone(),
        body_pos=body_pos,
        body_quat=body_quat,
        body_lin_vel=r(52, 3),
        body_ang_vel=r(52, 3),
        joint_q=r(153),
        joint_qd=r(153),
        obj_pos=r(3),
        obj_quat=quat_normalize(r(4)),
        obj_lin_vel=r(3),
        obj_ang_vel=r(3),
        contact=torch.randint(-1, 2, shape + (52,), generator=g).float(),
        obj_contact=torch.randint(0, 2, shape, generator=g).float(),
        ig=r(52, 3, scale=0.3),
    )
    return s.validate()


def yaw_transform(s: BodyState, yaw: torch.Tensor, shift_xy: torch.Tensor) -> BodyState:
    """Rotate the whole world about z by ``yaw`` [n] and translate by (shift_xy, 0)."""
    q = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]).expand(yaw.shape + (3,)), yaw)  # [n, 4]
    d = torch.cat([shift_xy, torch.zeros_like(shift_xy[..., :1])], -1)

    def vec(v: torch.Tensor) -> torch.Tensor:
        qq = q.reshape(q.shape[:1] + (1,) * (v.dim() - 2) + (4,)).expand(v.shape[:-1] + (4,))
        return quat_apply(qq, v)

    def pos(p: torch.Tensor) -> torch.Tensor:
        return vec(p) + d.reshape(d.shape[:1] + (1,) * (p.dim() - 2) + (3,))

    def rot(x: torch.Tensor) -> torch.Tensor:
        qq = q.reshape(q.shape[:1] + (1,) * (x.dim() - 2) + (4,)).expand(x.shape)
        return quat_mul(qq, x)

    return BodyState(
        root_pos=pos(s.root_pos), root_quat=rot(s.root_quat), body_pos=pos(s.body_pos), body_quat=rot(s.body_quat),
        body_lin_vel=vec(s.body_lin_vel), body_ang_vel=vec(s.body_ang_vel), joint_q=s.joint_q, joint_qd=s.joint_qd,
        obj_pos=pos(s.obj_pos), obj_quat=rot(s.obj_quat), obj_lin_vel=vec(s.obj_lin_vel), obj_ang_vel=vec(s.obj_ang_vel),
        contact=s.contact, obj_contact=s.obj_contact, ig=vec(s.ig),
    )


@pytest.fixture
def make_state() -> Callable[..., BodyState]:
    return random_state


@pytest.fixture
def world_yaw() -> Callable[..., BodyState]:
    return yaw_transform
