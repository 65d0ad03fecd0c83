# SPDX-License-Identifier: MIT
"""SimState views: zero copy into Newton's arrays; resets of a subset; velocity conventions."""

from __future__ import annotations

import torch

from dreamwarp.assets.kinematics import forward_kinematics, local_quat_from_hinges
from dreamwarp.assets.smplx import generic_offsets
from dreamwarp.rotations import quat_apply, quat_from_rotvec, quat_mul, quat_normalize
from dreamwarp.sim.state import ResetState

F32 = 4  # bytes


def _random_state(k: int, seed: int) -> ResetState:
    g = torch.Generator().manual_seed(seed)

    def r(*s):
        return torch.randn(*s, generator=g)

    return ResetState(
        root_pos=r(k, 3), root_quat=quat_normalize(r(k, 4)), joint_q=torch.rand(k, 153, generator=g) - 0.5,
        obj_pos=r(k, 3), obj_quat=quat_normalize(r(k, 4)), root_lin_vel=r(k, 3), root_ang_vel=r(k, 3),
        joint_qd=r(k, 153), obj_lin_vel=r(k, 3), obj_ang_vel=r(k, 3),
    )


def test_views_share_memory_with_warp_arrays(chair_sim):
    sim = chair_sim
    s, L = sim.state, sim.layout
    jq, jqd, bq, bqd = (sim.state_0.joint_q.ptr, sim.state_0.joint_qd.ptr, sim.state_0.body_q.ptr, sim.state_0.body_qd.ptr)
    assert s.raw_joint_q.data_ptr() == jq and s.root_pos.data_ptr() == jq
    assert s.root_quat.data_ptr() == jq + 3 * F32 and s.joint_q.data_ptr() == jq + 7 * F32
    assert s.obj_pos.data_ptr() == jq + L.object_coord * F32 and s.obj_quat.data_ptr() == jq + (L.object_coord + 3) * F32
    assert s.root_lin_vel.data_ptr() == jqd and s.root_ang_vel.data_ptr() == jqd + 3 * F32
    assert s.joint_qd.data_ptr() == jqd + 6 * F32 and s.obj_ang_vel.data_ptr() == jqd + (L.object_dof + 3) * F32
    assert s.body_pos.data_ptr() == bq and s.body_quat.data_ptr() == bq + 3 * F32
    assert s.body_com_lin_vel.data_ptr() == bqd and s.body_ang_vel.data_ptr() == bqd + 3 * F32
    assert s.body_lin_vel.data_ptr() == sim._origin_vel.ptr
    assert sim.targets.data_ptr() == sim.control.joint_target_q.ptr + 7 * F32
    assert s.joint_q.shape == (3, 153) and s.body_pos.shape == (3, 52, 3) and s.obj_quat.shape == (3, 4)
    # write-through both ways
    old = s.root_pos[1, 2].clone()
    s.root_pos[1, 2] = 5.0
    assert sim.state_0.joint_q.numpy()[L.coords + 2] == 5.0
    s.root_pos[1, 2] = old
    sim.targets[2, 4] = 0.25
    assert sim.control.joint_target_q.numpy()[2 * L.coords + 7 + 4] == 0.25
    sim.targets[2, 4] = 0.0
    host = sim.state_0.body_q.numpy()
    host[L.bodies + 3, 0] += 1.0  # numpy view of a CPU Warp array is itself zero copy
    assert s.body_pos[1, 3, 0] == float(host[L.bodies + 3, 0])
    host[L.bodies + 3, 0] -= 1.0


def test_reset_subset_fk_and_velocity_conventions(chair_sim):
    sim = chair_sim
    s = sim.state
    sim.reset(torch.arange(3), sim.default_state_for(3))
    before = s.snapshot()
    ids = torch.tensor([0, 2])
    st = _random_state(2, seed=0)
    sim.reset(ids, st)
    after = s.snapshot()
    for k, v in after.items():  # world 1 untouched
        assert torch.equal(v[1], before[k][1]), k
    off = generic_offsets(torch.float64)
    d = {k: getattr(st, k).double() for k in ("root_pos", "root_quat", "joint_q", "root_lin_vel", "root_ang_vel", "joint_qd")}
    pos, quat = forward_kinematics(d["root_pos"], d["root_quat"], local_quat_from_hinges(d["joint_q"]), off)
    assert (s.body_pos[ids].double() - pos).abs().max() < 1e-5
    dq = torch.minimum((s.body_quat[ids].double() - quat).abs().amax(-1), (s.body_quat[ids].double() + quat).abs().amax(-1))
    assert dq.max() < 1e-5

    def fk_at(eps: float) -> torch.Tensor:  # bodies after moving eps along the given velocities
        q = quat_mul(quat_from_rotvec(d["root_ang_vel"] * eps), d["root_quat"])  # world-frame angular velocity
        return forward_kinematics(d["root_pos"] + d["root_lin_vel"] * eps, q, local_quat_from_hinges(d["joint_q"] + d["joint_qd"] * eps), off)[0]

    v_fd = (fk_at(1e-5) - fk_at(-1e-5)) / 2e-5
    assert (s.body_lin_vel[ids].double() - v_fd).abs().max() < 1e-4  # body origins' velocity
    assert (s.body_com_lin_vel[ids].double() - v_fd).abs().max() > 1e-2  # Newton's own is at the COM
    # object: origin velocity round trip, Newton's free-joint velocity is the COM's
    com = sim._obj_com[ids]
    assert com.norm(dim=-1).min() > 1e-2  # the chair's COM is off its frame origin: the conversion matters
    assert torch.allclose(s.obj_lin_vel[ids], st.obj_lin_vel, atol=1e-5)
    assert torch.allclose(s.obj_ang_vel[ids], st.obj_ang_vel, atol=1e-6)
    r = quat_apply(st.obj_quat, com)
    assert torch.allclose(s.obj_com_lin_vel[ids], st.obj_lin_vel + torch.cross(st.obj_ang_vel, r, dim=-1), atol=1e-5)
    assert torch.allclose(s.obj_pos[ids], st.obj_pos) and torch.allclose(s.root_lin_vel[ids], st.root_lin_vel)
    assert torch.allclose(sim.targets[ids], st.joint_q)  # PD targets hold the new pose
    sim.reset(torch.arange(3), sim.default_state_for(3))
