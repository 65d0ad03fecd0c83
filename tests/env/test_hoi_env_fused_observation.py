# SPDX-License-Identifier: MIT
"""HoiEnv's fused observation (``HoiEnv.fuse_observation``): the batch-agnostic groups built once per step on the
pre- and post-reset states stacked give the observations, final observations, rewards and terminations of the unfused
step (each group built before and after the auto-reset), on a real env whose envs fail and reset inside the steps."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

sys.path.insert(0, str(Path(__file__).parent))
from host_sync_steps import steps_without_host_sync

N = 4


def _env(fused: bool, groups: tuple[str, ...] = ("teacher", "proprio", "goal", "privileged"), camera: bool = False) -> HoiEnv:
    # a low key-body threshold makes envs fail (and reset) within a few steps
    cfg = HoiEnvConfig(num_envs=N, object_name="box", groups=groups, camera=camera, seed=3,
                       terminations=TerminationConfig(key_body_error=0.05))
    env = HoiEnv(cfg, load_clips(None).clips)
    env.fuse_observation = fused
    return env


@pytest.mark.parametrize("groups", [("teacher", "proprio", "goal", "privileged"), ("proprio", "goal")])
def test_fused_step_equals_the_unfused_one(groups):
    fused, plain = _env(True, groups), _env(False, groups)
    o_f, o_p = fused.reset(), plain.reset()
    g = torch.Generator().manual_seed(0)
    ended = torch.zeros(N, dtype=torch.long)
    for step in range(6):
        a = 0.3 * torch.randn(N, 153, generator=g)
        o_f, r_f, te_f, tr_f, i_f = fused.step(a)
        o_p, r_p, te_p, tr_p, i_p = plain.step(a)
        assert list(o_f) == list(o_p) == list(i_f["final_obs"]) == list(i_p["final_obs"]), step  # same groups, same order
        for k in o_p:
            torch.testing.assert_close(o_f[k], o_p[k], rtol=1e-5, atol=1e-5, msg=f"obs[{k}] step {step}")
            torch.testing.assert_close(i_f["final_obs"][k], i_p["final_obs"][k], rtol=1e-5, atol=1e-5, msg=f"final[{k}] {step}")
        torch.testing.assert_close(r_f, r_p, rtol=1e-5, atol=1e-6)
        assert torch.equal(te_f, te_p) and torch.equal(tr_f, tr_p)
        done = te_p | tr_p
        ended += done.long()
        if done.any():  # the reset rows: the returned observation is the new episode's, the final one the old's
            k = groups[-1]
            assert not torch.allclose(o_p[k][done], i_p["final_obs"][k][done])
        for k in o_p:  # rows that did not reset: both are the same observation
            assert torch.equal(o_f[k][~done], i_f["final_obs"][k][~done])
    assert ended.sum() >= 2  # resets happened inside the compared steps
    for k in ("root_pos", "joint_q", "obj_pos"):  # the envs stayed in lockstep
        torch.testing.assert_close(getattr(fused.sim.state, k), getattr(plain.sim.state, k))


def test_fused_step_with_resets_makes_no_host_sync(no_host_sync):
    """The CPU twin of tests/env/test_hoi_env_cuda.py on the fused path (all groups, camera on)."""
    env = _env(True, camera=True)
    assert env.fuse_observation
    obs, info, dones = steps_without_host_sync(env, no_host_sync)
    assert dones > 0
    assert set(obs) == set(info["final_obs"]) == {"teacher", "proprio", "goal", "privileged", "image"}
