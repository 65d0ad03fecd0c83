# SPDX-License-Identifier: MIT
"""HoiEnvConfig.graph_step on a GPU: the whole control step (task terms, kernels, masked resets, physics) captured in
one torch CUDA graph; each replayed step equals an eager step from the same state, over steps with resets, and a
replayed step makes no host sync (skipped without CUDA)."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.graph_step import _clone_tree
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

pytestmark = pytest.mark.gpu

N = 8


def _env(device: str, graph_step: bool, camera: bool) -> HoiEnv:
    # a low key-body threshold makes some envs fail and reset inside the compared steps
    cfg = HoiEnvConfig(num_envs=N, device=device, object_name="box", camera=camera, seed=3, graph_step=graph_step,
                       terminations=TerminationConfig(key_body_error=0.05))
    return HoiEnv(cfg, load_clips(None).clips)


@pytest.mark.parametrize("camera", [False, True])
def test_graph_step_cuda_replay_equals_eager_over_resets(cuda_device, camera):
    graphed, eager = _env(cuda_device, True, camera), _env(cuda_device, False, camera)
    graphed.reset()
    g = torch.Generator(device=cuda_device).manual_seed(0)
    ended = 0
    for step in range(12):
        # the eager env starts every step from the graphed env's state: each replay is compared with one eager step
        # (contact order on the GPU is not bitwise deterministic, so free-running copies would drift apart)
        eager.load_state_dict(_clone_tree(graphed.state_dict()))  # copies: the graphed env's state is its static buffers
        a = 0.3 * torch.randn(N, 153, device=cuda_device, generator=g)
        o_g, r_g, te_g, tr_g, i_g = graphed.step(a)
        o_e, r_e, te_e, tr_e, i_e = eager.step(a)
        for k in o_e:
            torch.testing.assert_close(o_g[k], o_e[k], rtol=1e-3, atol=2e-3, msg=f"obs[{k}] step {step}")
            torch.testing.assert_close(i_g["final_obs"][k], i_e["final_obs"][k], rtol=1e-3, atol=2e-3, msg=f"final[{k}] {step}")
        torch.testing.assert_close(r_g, r_e, rtol=1e-3, atol=1e-3, msg=f"reward step {step}")
        assert torch.equal(te_g, te_e) and torch.equal(tr_g, tr_e), step
        assert torch.equal(i_g["clip"], i_e["clip"]) and torch.equal(i_g["progress"], i_e["progress"]), step
        if step >= graphed.graph_step.warmup:
            assert graphed.graph_step.graph is not None, graphed.graph_step.failed  # captured, not the eager fallback
            ended += int((te_g | tr_g).sum())
    assert ended > 0  # resets happened inside the replayed steps
    assert graphed.sim.step_count == eager.sim.step_count == 12  # replays advance the simulator's step count


def test_graph_step_cuda_replay_does_not_sync(cuda_device):
    env = _env(cuda_device, True, camera=True)
    env.reset()
    g = torch.Generator(device=cuda_device).manual_seed(0)
    for _ in range(env.graph_step.warmup + 1):  # warm-up steps and the captured one
        env.step(0.3 * torch.randn(N, 153, device=cuda_device, generator=g))
    assert env.graph_step.graph is not None, env.graph_step.failed
    torch.cuda.synchronize()
    dones = torch.zeros((), device=cuda_device)
    torch.cuda.set_sync_debug_mode("error")
    try:
        for _ in range(6):
            obs, r, term, trunc, info = env.step(0.3 * torch.randn(N, 153, device=cuda_device, generator=g))
            dones += (term | trunc).sum()
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert int(dones) > 0
    assert all(torch.isfinite(v).all() for v in obs.values())
