# SPDX-License-Identifier: MIT
"""RSSM: GRU formula, filtering vs imagination, resets, straight-through gradients, ablation switches."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.models.rssm import RSSM, LayerNormGRUCell, RSSMState
from dreamwarp.models.wm_config import RSSMConfig



pytestmark = pytest.mark.usefixtures("one_torch_thread")


CFG = RSSMConfig(deter=16, hidden=12, stoch=3, classes=5)
A, E = 4, 10


def make(cfg: RSSMConfig = CFG, seed: int = 0) -> RSSM:
    torch.manual_seed(seed)
    return RSSM(cfg, A, E)


def seq(T: int = 6, B: int = 3, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    embed = torch.randn(T, B, E, generator=g)
    act = torch.randn(T, B, A, generator=g)
    first = torch.zeros(T, B, dtype=torch.bool)
    first[0] = True
    first[3, 1] = True
    return embed, act, first


def test_layer_norm_gru_matches_hand_formula():
    torch.manual_seed(0)
    cell = LayerNormGRUCell(5, 4)
    x, h = torch.randn(2, 5), torch.randn(2, 4)
    z = torch.cat([x, h], -1) @ cell.linear.weight.T
    z = torch.nn.functional.layer_norm(z, (12,), cell.norm.weight, cell.norm.bias, 1e-3)
    r, c, u = z[:, :4], z[:, 4:8], z[:, 8:]
    r = torch.sigmoid(r)
    c = torch.tanh(r * c)
    u = torch.sigmoid(u - 1)
    assert torch.allclose(cell(x, h), u * c + (1 - u) * h, atol=1e-6)


def test_observe_shapes_and_onehot_states():
    rssm = make()
    post, prior = rssm.observe(*seq())
    assert post.deter.shape == (6, 3, 16) and post.stoch.shape == (6, 3, 3, 5) and prior.shape == (6, 3, 3, 5)
    assert torch.allclose(post.stoch.detach().sum(-1), torch.ones(6, 3, 3))
    assert torch.allclose(prior.sum(-1), torch.ones(6, 3, 3), atol=1e-6)


def test_imagine_equals_the_prior_path_of_the_filter():
    rssm = make()
    embed, act, first = seq()
    post, prior = rssm.observe(embed, act, first, sample=False)
    # one prior step from the posterior at t-1 with a_{t-1} gives exactly the filter's prior (and deter) at t
    for t in range(1, 6):
        keep = ~first[t]
        prev = post.map(lambda x: x[t - 1])
        step = rssm.imagine(prev, act[t].unsqueeze(0), sample=False)
        assert torch.allclose(step.probs[0][keep], prior[t][keep], atol=1e-6)
        assert torch.allclose(step.deter[0][keep], post.deter[t][keep], atol=1e-6)
    # several steps: imagine == repeated img_step with the prior mode fed back
    start = post.map(lambda x: x[2])
    acts = torch.randn(4, 3, A)
    roll = rssm.imagine(start, acts, sample=False)
    s = start
    for k in range(4):
        s = rssm.img_step(s, acts[k], sample=False)
        assert torch.allclose(roll.deter[k], s.deter) and torch.equal(roll.stoch[k], s.stoch)
        assert torch.equal(s.stoch.argmax(-1), s.probs.argmax(-1))


def test_is_first_restarts_from_the_learned_initial_state():
    rssm = make()
    with torch.no_grad():
        rssm.init_deter.normal_()
    embed, act, first = seq()
    post, _ = rssm.observe(embed, act, first, sample=False)
    # env 1 restarts at t=3: from there on it equals a fresh sequence starting at t=3 (whatever came before)
    sub, _ = rssm.observe(embed[3:, 1:2], act[3:, 1:2] * 0 + act[3:, 1:2], first[3:, 1:2], sample=False)
    assert torch.allclose(post.deter[3:, 1], sub.deter[:, 0], atol=1e-6)
    # the action at a restart is ignored: changing it changes nothing
    act2 = act.clone()
    act2[3, 1] += 5.0
    post2, _ = rssm.observe(embed, act2, first, sample=False)
    assert torch.allclose(post.deter, post2.deter)
    # the first step starts from h_0 = tanh(W): its deter is the GRU of the initial state
    init = rssm.initial(3)
    assert torch.allclose(init.deter, torch.tanh(rssm.init_deter).expand(3, -1))
    expected = rssm.transition(init, torch.zeros(3, A))
    assert torch.allclose(post.deter[0], expected, atol=1e-6)


def test_gradients_flow_through_straight_through_samples():
    rssm = make()
    embed, act, first = seq()
    embed.requires_grad_(True)
    post, _ = rssm.observe(embed, act, first, sample=True)
    # a loss on the *sampled* stoch only, at the first step: reaches embed[0] via the posterior probabilities
    w = torch.randn(3, 5)
    (g,) = torch.autograd.grad((post.stoch[0] * w).sum(), embed)
    assert float(g[0].abs().max()) > 0
    assert float(g[1:].abs().max()) == 0  # no leak from the future
    # a loss on later stoch reaches earlier embeddings through the recurrence (s_{t-1} -> h_t)
    post, _ = rssm.observe(embed, act, first, sample=True)
    (g,) = torch.autograd.grad((post.stoch[2] * w).sum(), embed)
    assert float(g[0].abs().max()) > 0


def test_imagine_repeated_uses_the_same_action_and_is_differentiable():
    rssm = make()
    start = rssm.observe(*seq(), sample=False)[0].map(lambda x: x[-1].detach())
    a = torch.randn(3, A, requires_grad=True)
    roll = rssm.imagine_repeated(start, a, 3)
    assert roll.deter.shape == (3, 3, 16) and roll.stoch.shape == (3, 3, 3, 5)
    ref = rssm.imagine(start, a.detach().expand(3, 3, A), sample=False)
    assert torch.allclose(roll.deter, ref.deter) and torch.equal(roll.stoch.detach(), ref.stoch)
    (g,) = torch.autograd.grad(roll.deter[-1].sum() + roll.stoch[-1].square().sum(), a)
    assert float(g.abs().max()) > 0
    with pytest.raises(ValueError, match="horizon"):
        rssm.imagine_repeated(start, a, 0)


def test_no_action_conditioning_ablation_ignores_actions():
    rssm = make(dataclasses.replace(CFG, action_conditioning=False))
    embed, act, first = seq()
    a, _ = rssm.observe(embed, act, first, sample=False)
    b, _ = rssm.observe(embed, torch.randn_like(act) * 10, first, sample=False)
    assert torch.allclose(a.deter, b.deter) and torch.equal(a.stoch, b.stoch)
    full = make()
    c, _ = full.observe(embed, act, first, sample=False)
    d, _ = full.observe(embed, act + 0.5, first, sample=False)
    assert not torch.allclose(c.deter, d.deter)


def test_no_recurrent_ablation_deter_depends_only_on_stoch_and_action():
    rssm = make(dataclasses.replace(CFG, recurrent=False))
    prev = rssm.observe(*seq(), sample=False)[0].map(lambda x: x[-1])
    other = RSSMState(torch.randn_like(prev.deter), prev.stoch, prev.probs)
    a = torch.randn(3, A)
    assert torch.allclose(rssm.transition(prev, a), rssm.transition(other, a))
    full = make()
    assert not torch.allclose(full.transition(prev, a), full.transition(other, a))


def test_action_clip_bounds_the_action_input():
    rssm = make()
    prev = rssm.initial(2)
    a = torch.tensor([[0.5, -3.0, 2.0, 0.0], [1.0, 1.0, -1.0, 0.2]])
    clipped = torch.tensor([[0.5, -1.0, 1.0, 0.0], [1.0, 1.0, -1.0, 0.2]])
    assert torch.allclose(rssm.transition(prev, a), rssm.transition(prev, clipped), atol=1e-6)
