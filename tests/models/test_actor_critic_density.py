# SPDX-License-Identifier: MIT
"""ActorCritic's Gaussian log-density and entropy: equal to torch.distributions.Normal's, without its
argument validation (a host sync per call on a GPU)."""

from __future__ import annotations

import math

import torch

from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig


def _policy() -> ActorCritic:
    return ActorCritic(7, 3, ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,), init_log_std=-1.3))


def test_log_prob_and_entropy_match_the_normal_distribution():
    torch.manual_seed(0)
    p = _policy()
    mu, a = torch.randn(5, 3, dtype=torch.float64), torch.randn(5, 3, dtype=torch.float64)
    p = p.double()
    std = float(p.std[0])  # exp of the float32-initialised log-std -1.3
    assert abs(std - math.exp(-1.3)) < 1e-6
    by_hand = (-((a - mu) ** 2) / (2 * std**2) - math.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)
    ref = torch.distributions.Normal(mu, torch.full_like(mu, std)).log_prob(a).sum(-1)
    torch.testing.assert_close(p.log_prob(mu, a), by_hand)
    torch.testing.assert_close(p.log_prob(mu, a), ref)
    torch.testing.assert_close(p.entropy(mu), torch.distributions.Normal(mu, torch.full_like(mu, std)).entropy().sum(-1))


def test_act_and_evaluate_do_not_sync(no_host_sync):
    p = _policy()
    obs = torch.randn(4, 7)
    with no_host_sync():
        out = p.act(obs)
        p.evaluate(obs, out.actions)
