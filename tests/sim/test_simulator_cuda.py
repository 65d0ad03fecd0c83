# SPDX-License-Identifier: MIT
"""GPU path: CUDA-graph replay equals eager stepping, views on the device, no torch sync (skipped without CUDA)."""

from __future__ import annotations

import pytest
import torch

pytestmark = pytest.mark.gpu


def _run(device: str, graph: bool, steps: int) -> tuple[object, dict]:
    from dreamwarp.assets.objects import get_object
    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.simulator import Simulator

    sim = Simulator(SimConfig(device=device, num_worlds=4, capture_graph=graph), get_object("box"))
    g = torch.Generator(device=device).manual_seed(0)
    for _ in range(steps):
        sim.step(torch.rand(4, 153, device=device, generator=g) * 0.2 - 0.1)  # PD targets (rad)
    return sim, sim.state.snapshot()


def test_graph_replay_matches_eager_and_stands(cuda_device):
    sim_g, s_g = _run(cuda_device, True, 10)
    sim_e, s_e = _run(cuda_device, False, 10)
    assert sim_g.graph_captured and not sim_e.graph_captured
    assert s_g["root_pos"].device.type == "cuda"
    for k in ("root_pos", "joint_q", "body_pos", "obj_pos"):
        assert torch.allclose(s_g[k], s_e[k], atol=2e-3), k  # contact order on the GPU is not bitwise deterministic
    assert torch.all(s_g["root_pos"][:, 2] > 0.85)
    assert sim_g.state.root_pos.data_ptr() == sim_g.state_0.joint_q.ptr


def test_step_and_reset_do_not_sync(cuda_device):
    sim, _ = _run(cuda_device, True, 2)
    acts = torch.zeros(4, 153, device=cuda_device)
    ids = torch.tensor([1, 3], device=cuda_device)
    st = sim.default_state_for(2)
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")  # torch raises on any synchronizing call
    try:
        for _ in range(3):
            sim.step(acts)
        sim.reset(ids, st)
        sim.step(acts)
    finally:
        torch.cuda.set_sync_debug_mode("default")
    torch.cuda.synchronize()
    assert torch.isfinite(sim.state.raw_joint_q).all()
    assert int(sim.nan_guard.count) == 0
