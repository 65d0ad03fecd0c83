# SPDX-License-Identifier: MIT
"""Simulator snapshot / restore: the restored simulator steps bit for bit like the snapshotted one
(MuJoCo's warm start included), an old snapshot without solver buffers restores cold with a warning."""

from __future__ import annotations

import logging

import torch

ALL = torch.arange(3)


def _run(sim, targets) -> list[torch.Tensor]:
    out = []
    for a in targets:
        sim.step(a)
        out.append(torch.cat([sim.state.raw_joint_q, sim.state.raw_joint_qd], dim=1).clone())
    return out


def test_restore_continues_bit_for_bit_and_old_snapshots_warn(chair_sim, caplog):
    sim = chair_sim
    sim.reset(ALL, sim.default_state_for(3))
    g = torch.Generator().manual_seed(0)
    actions = [0.02 * torch.randn(3, 153, generator=g) for _ in range(6)]  # PD targets (rad)
    _run(sim, actions[:3])
    snap = sim.snapshot()
    assert {"solver/qacc_warmstart", "solver/time", "nan_guard/fallback"} <= set(snap)
    assert snap["solver/qacc_warmstart"].abs().max() > 0  # mid-motion: a warm start worth keeping
    straight = _run(sim, actions[3:])
    sim.restore(snap)
    again = _run(sim, actions[3:])
    assert all(torch.equal(a, b) for a, b in zip(straight, again))
    # a snapshot of an older checkpoint (no solver buffers): restores, cold, with a warning; the steps then differ
    old = {k: snap[k] for k in ("joint_q", "joint_qd", "target_q")}
    with caplog.at_level(logging.WARNING, logger="dreamwarp.sim.simulator"):
        sim.restore(old)
    assert "restarts cold" in caplog.text and not sim.solver.mjw_data.qacc_warmstart.numpy().any()
    cold = _run(sim, actions[3:])
    assert not torch.equal(cold[0], straight[0]) and torch.allclose(cold[-1], straight[-1], atol=1e-2)
    sim.reset(ALL, sim.default_state_for(3))
