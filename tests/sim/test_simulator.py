# SPDX-License-Identifier: MIT
"""The simulator: PD hold, no self-collision, no host sync, mass scaling, a second solver."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dreamwarp.assets.objects import get_object
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.simulator import Simulator

ALL = torch.arange(3)


def test_pd_hold_of_t_pose_keeps_pelvis_up(chair_sim):
    sim = chair_sim
    sim.reset(ALL, sim.default_state_for(3))
    z0 = sim.state.root_pos[:, 2].clone()
    obj0 = sim.state.obj_pos.clone()
    repairs0 = int(sim.nan_guard.count)  # the fixture is shared: other tests may have poisoned worlds
    zero = torch.zeros(3, 153)
    for _ in range(30):  # 1 s at 30 Hz
        sim.step(zero)  # PD targets 0: the T-pose
        assert torch.all(sim.state.root_pos[:, 2] > 0.85)
    assert (sim.state.root_pos[:, 2] - z0).abs().max() < 0.03
    assert (sim.state.root_pos[:, :2]).abs().max() < 0.06
    assert sim.state.joint_q.abs().max() < 0.1
    assert (sim.state.obj_pos - obj0).abs().max() < 0.01  # the chair stands where it was put
    assert int(sim.nan_guard.count) == repairs0 and torch.all(sim.overflow == 0)
    sim.reset(ALL, sim.default_state_for(3))


def test_step_and_reset_make_no_host_sync(chair_sim, no_host_sync):
    sim = chair_sim
    targets = torch.zeros(3, 153)
    ids = torch.tensor([1])
    state = sim.default_state_for(1)
    sim.step(targets)
    with no_host_sync():
        sim.step(targets)
        sim.step(targets=sim.targets.clone())
        sim.reset(ids, state)
        sim.step()
    sim.reset(ALL, sim.default_state_for(3))


def test_host_sync_guard_catches_syncs(no_host_sync):
    x = torch.ones(3)
    for bad in (lambda: x.sum().item(), lambda: bool(x.any()), lambda: x[x > 0], lambda: x.cpu(), lambda: torch.nonzero(x),
                lambda: x[[0, 2]], lambda: torch.as_tensor([0, 1])):
        with pytest.raises(no_host_sync.error), no_host_sync():
            bad()
    for i in (1, slice(0, 2), torch.arange(2)):  # a Python scalar written through any index is a host-to-device copy
        with pytest.raises(no_host_sync.error), no_host_sync():
            x[i] = 2.0
    with no_host_sync():
        x[torch.arange(2)] = torch.full((2,), 2.0)  # long-index writes of device tensors are fine
        x.index_fill_(0, torch.arange(1, 2), 3.0)
    assert x.tolist() == [2.0, 3.0, 1.0]


def test_no_self_collision_but_ground_and_object(chair_sim):
    mm = chair_sim.solver.mj_model
    ct, ca, body = mm.geom_contype, mm.geom_conaffinity, mm.geom_bodyid
    names = [mm.body(int(b)).name for b in body]
    hum = np.array([n.startswith("_World_humanoid") for n in names])  # body labels are the stage's prim paths
    obj = np.array([n.startswith("_World_object") for n in names])
    ground = body == 0
    pair = ((ct[:, None] & ca[None, :]) | (ct[None, :] & ca[:, None])) != 0
    assert hum.sum() == 52 and obj.sum() == 6 and ground.sum() == 1
    assert not pair[np.ix_(hum, hum)].any()
    assert pair[np.ix_(hum, ground)].all() and pair[np.ix_(hum, obj)].all() and pair[np.ix_(obj, ground)].all()


def test_object_mass_scale_per_world(chair_sim):
    sim = chair_sim
    base = sim.object_base_mass.clone()
    assert torch.allclose(base, torch.full((3,), sim.obj.mass), rtol=1e-4)  # density x volume (docs/task.md#objects)
    sim.set_object_mass_scale(torch.tensor([1.0, 2.0, 5.0]))
    ob = sim.layout.object_body
    assert torch.allclose(sim._body_mass[:, ob], base * torch.tensor([1.0, 2.0, 5.0]))
    mj_mass = sim.solver.mjw_model.body_mass.numpy()[:, -1]  # MuJoCo body 0 is the world; the object is last
    assert mj_mass == pytest.approx((base * torch.tensor([1.0, 2.0, 5.0])).numpy(), rel=1e-5)
    sim.set_object_mass_scale(1.0)
    assert sim.solver.mjw_model.body_mass.numpy()[:, -1] == pytest.approx(base.numpy(), rel=1e-5)


def test_bad_inputs_are_named(chair_sim):
    with pytest.raises(ValueError, match=r"targets must be \[3, 153\]"):
        chair_sim.step(torch.zeros(3, 152))
    with pytest.raises(ValueError, match="1-D long"):
        chair_sim.reset(torch.tensor([0.0]), chair_sim.default_state_for(1))
    with pytest.raises(ValueError, match="unknown solver"):
        SimConfig(solver="physx")
    with pytest.raises(ValueError, match="one world only"):
        SimConfig(solver="mujoco_cpu", num_worlds=2)


@pytest.mark.slow
def test_second_solver_steel_constructs_and_steps():
    sim = Simulator(SimConfig(num_worlds=1, solver="steel"), get_object("box"))
    for _ in range(6):
        sim.step(torch.zeros(1, 153))
    assert torch.isfinite(sim.state.raw_joint_q).all() and torch.isfinite(sim.state.body_pos).all()
    assert sim.state.root_pos[0, 2] > 0.85
    assert int(sim.nan_guard.count) == 0


def test_reset_where_matches_reset_by_ids_without_host_sync(chair_sim, no_host_sync):
    sim = chair_sim
    sim.reset(ALL, sim.default_state_for(3))
    for _ in range(3):
        sim.step(torch.full((3, 153), 0.05))  # PD targets (rad)
    before = sim.state.raw_joint_q.clone()
    target = sim.default_state_for(3)
    shifted = type(target)(target.root_pos + torch.tensor([0.3, 0.0, 0.0]), target.root_quat, target.joint_q + 0.02,
                           target.obj_pos, target.obj_quat)
    mask = torch.tensor([True, False, True])
    with no_host_sync():
        sim.reset_where(mask, shifted)
    assert torch.equal(sim.state.raw_joint_q[1], before[1])  # untouched world
    assert torch.allclose(sim.state.root_pos[[0, 2]], shifted.root_pos[[0, 2]])
    assert torch.allclose(sim.state.joint_q[[0, 2]], shifted.joint_q[[0, 2]])
    # FK ran for the reset worlds: body 0 is at the new root position
    assert torch.allclose(sim.state.body_pos[[0, 2], 0], shifted.root_pos[[0, 2]], atol=1e-6)
    assert torch.allclose(sim.targets[[0, 2]], shifted.joint_q[[0, 2]])
    with pytest.raises(ValueError, match="bool"):
        sim.reset_where(torch.tensor([1, 0, 1]), shifted)
    sim.reset(ALL, sim.default_state_for(3))


def test_contact_forces_are_exported(chair_sim):
    """The contact_f observable holds the ground reaction of a standing humanoid (about m g)."""
    sim = chair_sim
    sim.reset(ALL, sim.default_state_for(3))
    for _ in range(10):
        sim.step(torch.zeros(3, 153))
    n = int(sim.contacts.rigid_contact_count.numpy()[0])
    f = torch.as_tensor(sim.contact_f.numpy()[:n, :3])
    total_mass = float(sim._body_mass[:, : sim.layout.object_body].sum() + sim._body_mass[:, sim.layout.object_body].sum())
    assert n > 0 and f.norm(dim=-1).sum() > 0.5 * total_mass * 9.81  # humanoids + chairs rest on contacts
    sim.reset(ALL, sim.default_state_for(3))
