# SPDX-License-Identifier: MIT
"""NaN guard: detection, saving, counting and repair; in the simulator, a poisoned world."""

from __future__ import annotations

import math

import torch

from dreamwarp.sim.nan_guard import NanGuard


def test_guard_on_plain_tensors():
    g = NanGuard(num_worlds=3, coords=2, dofs=1, history=2, device="cpu")
    g.set_fallback(torch.arange(3), torch.full((3, 2), 7.0), torch.full((3, 1), 8.0))
    q, qd = torch.zeros(3, 2), torch.zeros(3, 1)
    for step in range(3):  # pre-step states 0, 1, 2 (the ring keeps the last two)
        q.fill_(float(step))
        g.record(q, qd)
        if step < 2:
            assert not g.check(q, qd).any()
    q[1, 0] = math.nan
    qd[2, 0] = math.inf
    bad = g.check(q, qd)
    assert bad.tolist() == [False, True, True]
    assert int(g.count) == 2 and g.world_counts.tolist() == [0, 1, 1]
    assert g.saved_step.tolist() == [-1, 2, 2]
    assert g.saved_history[1, :, 0].tolist() == [1.0, 2.0]  # oldest first
    assert math.isnan(g.saved_bad[1, 0]) and math.isinf(g.saved_bad[2, 2])
    assert q[1].tolist() == [7.0, 7.0] and qd[1].tolist() == [8.0] and q[2].tolist() == [7.0, 7.0]  # repaired
    assert q[0].tolist() == [2.0, 2.0]  # a healthy world is left alone
    assert g.report() == {"repairs": 2, "worlds": [1, 2], "per_world": [1, 1]}


def test_poisoned_world_is_reset_counted_and_saved(chair_sim, tmp_path):
    sim = chair_sim
    guard = sim.nan_guard
    all_ids = torch.arange(3)
    sim.reset(all_ids, sim.default_state_for(3))
    count0, wc0 = int(guard.count), guard.world_counts.clone()
    zero = torch.zeros(3, 153)
    sim.step(zero)
    sim.step(zero)
    healthy = sim.state.snapshot()
    sim.state.joint_q[1, 10] = math.nan  # poison world 1
    sim.state.root_lin_vel[1, 0] = math.inf
    sim.step(zero)
    assert int(guard.count) == count0 + 1
    assert (guard.world_counts - wc0).tolist() == [0, 1, 0]
    assert guard.last_bad.tolist() == [False, True, False]
    assert int(guard.saved_step[1]) == int(guard.step_index) - 1
    newest = guard.saved_history[1, -1]
    assert math.isnan(newest[7 + 10]) and torch.isfinite(guard.saved_history[1, -2]).all()  # the poisoned pre-step state
    assert not torch.isfinite(guard.saved_bad[1]).all()
    # world 1 is back at its fallback (the default state), consistent bodies, finite everywhere
    assert torch.isfinite(sim.state.raw_joint_q).all() and torch.isfinite(sim.state.raw_body_q).all()
    assert torch.equal(sim.state.raw_joint_q[1], guard.fallback[1, : sim.layout.coords])
    fresh = sim.default_state
    assert torch.allclose(sim.state.root_pos[1], fresh.root_pos[0]) and sim.state.body_pos[1, :, 2].min() > -0.05
    # worlds 0 and 2 kept simulating from where they were
    assert not torch.equal(sim.state.raw_joint_q[0], guard.fallback[0, : sim.layout.coords])
    assert (sim.state.root_pos[[0, 2]] - healthy["root_pos"][[0, 2]]).abs().max() < 0.01
    sim.step(zero)
    sim.step(zero)
    assert int(guard.count) == count0 + 1 and not guard.last_bad.any()
    assert torch.all(sim.state.root_pos[:, 2] > 0.85)
    assert guard.dump(tmp_path / "nan.pt") >= 1
    saved = torch.load(tmp_path / "nan.pt")
    assert 1 in saved["world"].tolist() and saved["history"].shape[1:] == (sim.cfg.nan_history, sim.layout.coords + sim.layout.dofs)
    sim.reset(all_ids, sim.default_state_for(3))
