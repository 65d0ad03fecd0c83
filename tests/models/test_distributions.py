# SPDX-License-Identifier: MIT
"""Unimix categoricals, straight-through samples, KL balance with free bits (against hand computations)."""

from __future__ import annotations

import math

import torch

from dreamwarp.models.distributions import (categorical_kl, kl_balance, mode_onehot, sample_onehot, symexp, symlog,
                                            unimix_probs)


def test_symlog_symexp_inverse_and_values():
    x = torch.tensor([-100.0, -1.0, 0.0, 0.5, 3.0, 1e4])
    assert torch.allclose(symexp(symlog(x)), x, rtol=1e-5)
    assert math.isclose(float(symlog(torch.tensor(3.0))), math.log(4.0), rel_tol=1e-6)
    assert math.isclose(float(symlog(torch.tensor(-1.0))), -math.log(2.0), rel_tol=1e-6)


def test_unimix_probs_mix_with_uniform():
    logits = torch.tensor([[10.0, 0.0, -10.0, 0.0]])
    p = unimix_probs(logits, 0.01)
    soft = torch.softmax(logits, -1)
    assert torch.allclose(p, 0.99 * soft + 0.01 / 4)
    assert torch.allclose(p.sum(-1), torch.ones(1))
    assert float(p.min()) >= 0.01 / 4 - 1e-9


def test_kl_balance_against_hand_computation():
    # two samples, S=2 categoricals of C=2 classes with explicit probabilities
    post = torch.tensor([[[0.9, 0.1], [0.5, 0.5]], [[0.6, 0.4], [0.2, 0.8]]]).reshape(1, 2, 2, 2)
    prior = torch.tensor([[[0.5, 0.5], [0.5, 0.5]], [[0.3, 0.7], [0.9, 0.1]]]).reshape(1, 2, 2, 2)

    def kl(p, q):
        return sum(p[i] * math.log(p[i] / q[i]) for i in range(2))

    hand = []
    for b in range(2):
        hand.append(sum(kl(post[0, b, s].tolist(), prior[0, b, s].tolist()) for s in range(2)))
    assert torch.allclose(categorical_kl(post, prior)[0], torch.tensor(hand), atol=1e-6)
    free, dyn_s, rep_s = 0.5, 0.5, 0.1
    loss, terms = kl_balance(post, prior, free, dyn_s, rep_s)
    floored = sum(max(k, free) for k in hand) / 2
    assert hand[0] < free < hand[1]  # the floor bites on one sample only
    assert math.isclose(float(terms["kl"]), sum(hand) / 2, rel_tol=1e-5)
    assert math.isclose(float(terms["kl_dyn"]), floored, rel_tol=1e-5)
    assert math.isclose(float(loss), (dyn_s + rep_s) * floored, rel_tol=1e-5)


def test_kl_balance_gradients_dyn_to_prior_rep_to_post_and_free_bits_zero_grad():
    torch.manual_seed(0)
    post_logits = torch.randn(3, 4, 5, 6, requires_grad=True)
    prior_logits = torch.randn(3, 4, 5, 6, requires_grad=True)
    post, prior = unimix_probs(post_logits, 0.01), unimix_probs(prior_logits, 0.01)
    # dyn only (rep scale 0): the posterior gets no gradient
    loss, _ = kl_balance(post, prior, 0.0, 1.0, 0.0)
    g_post, g_prior = torch.autograd.grad(loss, [post_logits, prior_logits])
    assert float(g_post.abs().max()) == 0.0 and float(g_prior.abs().max()) > 0
    # rep only: the prior gets no gradient
    post, prior = unimix_probs(post_logits, 0.01), unimix_probs(prior_logits, 0.01)
    loss, _ = kl_balance(post, prior, 0.0, 0.0, 1.0)
    g_post, g_prior = torch.autograd.grad(loss, [post_logits, prior_logits])
    assert float(g_prior.abs().max()) == 0.0 and float(g_post.abs().max()) > 0
    # every KL below the free bits: no gradient at all
    post, prior = unimix_probs(post_logits, 0.01), unimix_probs(prior_logits, 0.01)
    big = float(categorical_kl(post, prior).detach().max()) + 1.0
    loss, _ = kl_balance(post, prior, big, 0.5, 0.1)
    assert loss.requires_grad
    g_post, g_prior = torch.autograd.grad(loss, [post_logits, prior_logits])
    assert float(g_post.abs().max()) == 0.0 and float(g_prior.abs().max()) == 0.0
    assert math.isclose(float(loss.detach()), 0.6 * big, rel_tol=1e-6)


def test_straight_through_sample_is_onehot_with_probs_gradient():
    torch.manual_seed(0)
    logits = torch.randn(64, 3, 4, requires_grad=True)
    probs = unimix_probs(logits, 0.01)
    s = sample_onehot(probs)
    assert torch.allclose(s.detach().sum(-1), torch.ones(64, 3))
    assert torch.allclose(s.detach(), s.detach().round(), atol=1e-6)
    w = torch.randn(4)
    (g,) = torch.autograd.grad((s * w).sum(), logits, retain_graph=True)
    (g_ref,) = torch.autograd.grad((probs * w).sum(), logits)  # d(onehot + p - sg(p)) = dp
    assert torch.allclose(g, g_ref) and float(g.abs().max()) > 0
    m = mode_onehot(probs)
    assert torch.equal(m.detach().argmax(-1), probs.detach().argmax(-1))


def test_sample_frequencies_follow_probs():
    torch.manual_seed(1)
    probs = torch.tensor([0.7, 0.2, 0.1]).expand(20000, 1, 3)
    freq = sample_onehot(probs).detach().mean(0)[0]
    assert torch.allclose(freq, torch.tensor([0.7, 0.2, 0.1]), atol=0.02)
