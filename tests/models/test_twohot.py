# SPDX-License-Identifier: MIT
"""Symlog two-hot encoding, mean and log-likelihood (the Dreamer critic) against hand values."""

from __future__ import annotations

import math

import torch

from dreamwarp.models.distributions import symexp
from dreamwarp.models.twohot import SymlogTwoHot


def test_encoding_on_a_bin_between_bins_and_outside_the_range():
    d = SymlogTwoHot(bins=5, low=-2.0, high=2.0)  # symlog bins -2, -1, 0, 1, 2
    on = d.encode(symexp(torch.tensor(1.0)))
    torch.testing.assert_close(on, torch.tensor([0.0, 0.0, 0.0, 1.0, 0.0]))
    mid = d.encode(symexp(torch.tensor(-0.25)))  # a quarter of the way from bin 0 (symlog 0) towards bin -1
    torch.testing.assert_close(mid, torch.tensor([0.0, 0.25, 0.75, 0.0, 0.0]))
    torch.testing.assert_close(d.encode(torch.tensor([1e6, -1e6])),
                               torch.tensor([[0.0, 0, 0, 0, 1], [1, 0, 0, 0, 0]]))
    assert torch.allclose(d.encode(torch.randn(7, 3) * 5).sum(-1), torch.ones(7, 3))


def test_mean_and_log_prob():
    d = SymlogTwoHot()  # v1: 255 bins over [-20, 20]
    zero = torch.zeros(4, 255)
    torch.testing.assert_close(d.mean(zero), torch.zeros(4), atol=1e-5, rtol=0)  # the zero-initialised critic
    target = torch.tensor([0.0, 3.0, -40.0, 1234.0])
    torch.testing.assert_close(d.log_prob(zero, target), torch.full((4,), -math.log(255.0)))
    logits = torch.log(d.encode(target).clamp_min(1e-12))  # the distribution that is the target's two-hot
    torch.testing.assert_close(d.mean(logits), target, rtol=1e-4, atol=1e-4)
    # the two-hot target is the likeliest of all: its log-likelihood beats a shifted one
    assert bool((d.log_prob(logits, target) > d.log_prob(logits, target + 5.0)).all())
