# SPDX-License-Identifier: MIT
"""A helper of the no-host-sync tests of HoiEnv's step paths (test_graph_step.py, test_hoi_env_fused_observation.py)."""

from __future__ import annotations

import torch

from dreamwarp.env.hoi_env import HoiEnv


def steps_without_host_sync(env: HoiEnv, no_host_sync, steps: int = 4) -> tuple[dict, dict, int]:
    """Reset ``env``, take one step (it binds what a first step binds), then ``steps`` steps under ``no_host_sync``;
    actions [N, A] seeded random. Returns the last observation and info and how many episodes ended in those steps."""
    env.reset()
    g = torch.Generator().manual_seed(0)
    env.step(0.3 * torch.randn(env.num_envs, env.num_actions, generator=g))
    dones = torch.zeros(())
    with no_host_sync():
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(0.3 * torch.randn(env.num_envs, env.num_actions, generator=g))
            dones += (term | trunc).sum()
    return obs, info, int(dones)
