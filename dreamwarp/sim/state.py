# SPDX-License-Identifier: MIT
"""SimState: torch views [N, ...] of the simulator's Warp arrays, created once, valid for the run.

Shapes: N worlds, B humanoid bodies, D hinges (SMPL-X: 52, 153; the per-world layout below is SMPL-X's).
Quaternions xyzw. All world frame, z up.

Zero-copy views (``wp.to_torch`` + reshape + slicing; writes go straight into Newton's arrays):

* from ``state.joint_q`` [N, 167]: ``root_pos`` [N, 3], ``root_quat`` [N, 4], ``joint_q`` [N, 153]
  (hinge angles, DOF_NAMES order), ``obj_pos`` [N, 3], ``obj_quat`` [N, 4];
* from ``state.joint_qd`` [N, 165]: ``root_lin_vel`` [N, 3] (pelvis origin = its centre of mass, so
  this is the origin's velocity), ``root_ang_vel`` [N, 3], ``joint_qd`` [N, 153] (hinge rates),
  ``obj_ang_vel`` [N, 3], ``obj_com_lin_vel`` [N, 3] (velocity of the object's centre of mass);
* from ``state.body_q`` [N, 53, 7]: ``body_pos`` [N, 52, 3] (body origins = joint positions, what
  the clips store), ``body_quat`` [N, 52, 4];
* from ``state.body_qd`` [N, 53, 6]: ``body_ang_vel`` [N, 52, 3], ``body_com_lin_vel`` [N, 52, 3].

One layout conversion: Newton reports a body's linear velocity at its centre of mass
(``State.body_qd``: "linear velocity relative to the body's center of mass in world frame").
The clips' body positions are body origins, so ``body_lin_vel`` [N, 52, 3] and ``obj_lin_vel``
[N, 3] are the origins' velocities ``v_o = v_com - w x (R c)`` (c = centre of mass in the body
frame), computed on the device by :func:`origin_velocity_kernel` into one preallocated buffer at
the end of every control step (inside the CUDA graph) and after every reset.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import warp as wp

import newton
from dreamwarp.sim.world import WorldLayout


@wp.kernel
def origin_velocity_kernel(
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_com: wp.array(dtype=wp.vec3),
    out: wp.array(dtype=wp.vec3),
):
    """Linear velocity of each body's origin from Newton's (v_com, w) twist, world frame."""
    i = wp.tid()
    rot = wp.transform_get_rotation(body_q[i])
    twist = body_qd[i]
    v_com = wp.spatial_top(twist)
    w = wp.spatial_bottom(twist)
    out[i] = v_com - wp.cross(w, wp.quat_rotate(rot, body_com[i]))


@dataclass
class SimState:
    """Views of one Newton State (see the module docstring). ``raw_*`` are the whole per-world rows."""

    raw_joint_q: torch.Tensor  # [N, 167]
    raw_joint_qd: torch.Tensor  # [N, 165]
    raw_body_q: torch.Tensor  # [N, 53, 7]
    raw_body_qd: torch.Tensor  # [N, 53, 6]
    origin_lin_vel: torch.Tensor  # [N, 53, 3] (converted buffer)

    root_pos: torch.Tensor
    root_quat: torch.Tensor
    joint_q: torch.Tensor
    obj_pos: torch.Tensor
    obj_quat: torch.Tensor
    root_lin_vel: torch.Tensor
    root_ang_vel: torch.Tensor
    joint_qd: torch.Tensor
    obj_com_lin_vel: torch.Tensor
    obj_ang_vel: torch.Tensor
    body_pos: torch.Tensor
    body_quat: torch.Tensor
    body_lin_vel: torch.Tensor
    body_ang_vel: torch.Tensor
    body_com_lin_vel: torch.Tensor
    obj_lin_vel: torch.Tensor

    @classmethod
    def from_newton(cls, state: newton.State, origin_vel: wp.array, layout: WorldLayout, num_worlds: int) -> SimState:
        n, L = num_worlds, layout
        jq = wp.to_torch(state.joint_q).view(n, L.coords)
        jqd = wp.to_torch(state.joint_qd).view(n, L.dofs)
        bq = wp.to_torch(state.body_q).view(n, L.bodies, 7)
        bqd = wp.to_torch(state.body_qd).view(n, L.bodies, 6)
        ov = wp.to_torch(origin_vel).view(n, L.bodies, 3)
        c0, d0, oc, od, ob = L.humanoid.coord_start, L.humanoid.dof_start, L.object_coord, L.object_dof, L.object_body
        hb = slice(L.humanoid.body_start, L.humanoid.body_start + L.humanoid.num_bodies)
        return cls(
            raw_joint_q=jq,
            raw_joint_qd=jqd,
            raw_body_q=bq,
            raw_body_qd=bqd,
            origin_lin_vel=ov,
            root_pos=jq[:, c0 : c0 + 3],
            root_quat=jq[:, c0 + 3 : c0 + 7],
            joint_q=jq[:, L.hinge_coords],
            obj_pos=jq[:, oc : oc + 3],
            obj_quat=jq[:, oc + 3 : oc + 7],
            root_lin_vel=jqd[:, d0 : d0 + 3],
            root_ang_vel=jqd[:, d0 + 3 : d0 + 6],
            joint_qd=jqd[:, L.hinge_dofs],
            obj_com_lin_vel=jqd[:, od : od + 3],
            obj_ang_vel=jqd[:, od + 3 : od + 6],
            body_pos=bq[:, hb, 0:3],
            body_quat=bq[:, hb, 3:7],
            body_lin_vel=ov[:, hb],
            body_ang_vel=bqd[:, hb, 3:6],
            body_com_lin_vel=bqd[:, hb, 0:3],
            obj_lin_vel=ov[:, ob],
        )

    def snapshot(self) -> dict[str, torch.Tensor]:
        """Copies of every named view (for logging or tests); stays on the device."""
        names = ("root_pos", "root_quat", "joint_q", "root_lin_vel", "root_ang_vel", "joint_qd", "body_pos", "body_quat",
                 "body_lin_vel", "body_ang_vel", "obj_pos", "obj_quat", "obj_lin_vel", "obj_ang_vel")
        return {k: getattr(self, k).clone() for k in names}


@dataclass
class ResetState:
    """A state to put worlds into, [K, ...] for K worlds; velocities default to zero.

    Linear velocities are of the body origins (root = pelvis, object = object frame origin), as
    finite differences of clip positions give them; the simulator converts the object's to its
    centre of mass for Newton.
    """

    root_pos: torch.Tensor  # [K, 3]
    root_quat: torch.Tensor  # [K, 4] xyzw
    joint_q: torch.Tensor  # [K, D] hinge angles (D = 153 for SMPL-X)
    obj_pos: torch.Tensor  # [K, 3]
    obj_quat: torch.Tensor  # [K, 4] xyzw
    root_lin_vel: torch.Tensor | None = None  # [K, 3]
    root_ang_vel: torch.Tensor | None = None  # [K, 3]
    joint_qd: torch.Tensor | None = None  # [K, D]
    obj_lin_vel: torch.Tensor | None = None  # [K, 3]
    obj_ang_vel: torch.Tensor | None = None  # [K, 3]

    def __post_init__(self) -> None:
        k = self.root_pos.shape[0]
        d = self.joint_q.shape[-1]  # the robot's hinge count (153 for SMPL-X): the simulator checks it
        want = {"root_pos": 3, "root_quat": 4, "joint_q": d, "obj_pos": 3, "obj_quat": 4, "root_lin_vel": 3,
                "root_ang_vel": 3, "joint_qd": d, "obj_lin_vel": 3, "obj_ang_vel": 3}
        for name, width in want.items():
            t = getattr(self, name)
            if t is not None and tuple(t.shape) != (k, width):
                raise ValueError(f"ResetState.{name} must be [{k}, {width}], got {list(t.shape)}")

    @property
    def num(self) -> int:
        return int(self.root_pos.shape[0])

    def velocity(self, name: str) -> torch.Tensor:
        t = getattr(self, name)
        return t if t is not None else self.root_pos.new_zeros(self.num, self.joint_q.shape[-1] if name == "joint_qd" else 3)
