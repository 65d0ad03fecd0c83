# SPDX-License-Identifier: MIT
"""Rollout storage: GAE against a plain-Python reference, minibatch coverage, errors."""

import pytest
import torch

from dreamwarp.learn.algorithms.rollout_storage import RolloutStorage


def test_gae_matches_python_reference():
    g = torch.Generator().manual_seed(0)
    h, n, gamma, lam = 6, 3, 0.99, 0.95
    st = RolloutStorage(n, h, obs_dim=2, action_dim=1)
    rewards, values = torch.rand(h, n, generator=g), torch.rand(h, n, generator=g)
    dones = torch.rand(h, n, generator=g) < 0.3
    for t in range(h):
        st.add(obs=torch.zeros(n, 2), rewards=rewards[t], values=values[t], dones=dones[t])
    last = torch.rand(n, generator=g)
    st.compute_returns(last, gamma, lam)
    for e in range(n):
        adv = 0.0
        for t in reversed(range(h)):
            nv = last[e] if t == h - 1 else values[t + 1, e]
            nd = 0.0 if dones[t, e] else 1.0
            delta = rewards[t, e] + gamma * nv * nd - values[t, e]
            adv = delta + gamma * lam * nd * adv
            assert st["advantages"][t, e].item() == pytest.approx(float(adv), rel=1e-5, abs=1e-6)
            assert st["returns"][t, e].item() == pytest.approx(float(adv + values[t, e]), rel=1e-5, abs=1e-6)


def test_minibatches_cover_the_batch_each_epoch_and_check_sizes():
    st = RolloutStorage(4, 3, obs_dim=1, action_dim=1, extra={"teacher_mu": (1,)})
    for t in range(3):
        st.add(obs=(torch.arange(4.0) + 10 * t)[:, None], teacher_mu=torch.full((4, 1), float(t)))
    with pytest.raises(RuntimeError, match="full"):
        st.add(obs=torch.zeros(4, 1))
    seen = [b["obs"].squeeze(-1) for b in st.minibatches(4, 2, torch.Generator().manual_seed(0))]
    assert len(seen) == 6
    all_values = sorted((torch.arange(4.0)[None] + 10 * torch.arange(3.0)[:, None]).flatten().tolist())
    assert sorted(torch.cat(seen[:3]).tolist()) == all_values and sorted(torch.cat(seen[3:]).tolist()) == all_values
    with pytest.raises(ValueError, match="must divide"):
        next(st.minibatches(5, 1))
    with pytest.raises(KeyError, match="no field"):
        st.clear() or st.add(nope=torch.zeros(4))
