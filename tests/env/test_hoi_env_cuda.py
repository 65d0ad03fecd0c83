# SPDX-License-Identifier: MIT
"""HoiEnv on a GPU: a full task step (physics graph, kernels, task terms, masked resets) makes no
torch host synchronisation (skipped without CUDA)."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

pytestmark = pytest.mark.gpu


def test_step_with_resets_does_not_sync(cuda_device):
    # a low key-body threshold makes some envs fail and reset inside the checked steps
    env = HoiEnv(HoiEnvConfig(num_envs=8, device=cuda_device, object_name="box", camera=True,
                              terminations=TerminationConfig(key_body_error=0.05)), load_clips(None).clips)
    obs = env.reset()
    g = torch.Generator(device=cuda_device).manual_seed(0)
    for _ in range(2):
        obs, *_ = env.step(0.3 * torch.randn(8, 153, device=cuda_device, generator=g))
    torch.cuda.synchronize()
    dones = torch.zeros((), device=cuda_device)
    torch.cuda.set_sync_debug_mode("error")
    try:
        for _ in range(6):
            obs, r, term, trunc, info = env.step(0.3 * torch.randn(8, 153, device=cuda_device, generator=g))
            dones += (term | trunc).sum()
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert int(dones) > 0  # resets happened inside the checked window
    assert all(torch.isfinite(v).all() for v in obs.values())
    assert obs["teacher"].device.type == "cuda" and obs["image"].shape == (8, 2, 32, 32)
