# SPDX-License-Identifier: MIT
"""The Dreamer baseline's imagination actor-critic and its loop: the actor loss's sign and scale by hand,
imagination shapes and weights, gradient isolation (``torch.autograd.grad`` of the library's actor and critic losses
over every parameter: neither reaches the representation, the continuation head or the other net's update),
the slow critic, and the algorithm's records, update cadence and exact state round trip on the point-mass env."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.learn.algorithms.imagination import (
    ImaginationConfig,
    actor_loss,
    imagine,
)

sys.path.insert(0, str(Path(__file__).parent))
from dreamer_helpers import point_mass_dreamer
from point_mass_env import PointMassEnv


# --------------------------------------------------------------------------------------------- the actor loss
def test_actor_loss_backprop_sign_and_scale():
    ret = torch.tensor([[3.0, 1.0]], requires_grad=True)
    base = torch.tensor([[1.0, 1.0]])
    weight = torch.tensor([[1.0, 0.5]])
    ent = torch.tensor([[2.0, 4.0]])
    loss = actor_loss(ret, base, torch.tensor(2.0), weight, ent, None, 0.1, "backprop")
    # mean(w * (-(R - v) / S - eta H)) = mean(1 * (-1 - 0.2), 0.5 * (0 - 0.4)) = (-1.2 - 0.2) / 2
    assert float(loss.detach()) == pytest.approx(-0.7)
    loss.backward()
    torch.testing.assert_close(ret.grad, torch.tensor([[-0.25, -0.125]]))  # -w / (S * count): higher returns help


def test_actor_loss_reinforce_uses_the_detached_advantage():
    ret = torch.tensor([[3.0, -1.0]], requires_grad=True)
    logpi = torch.tensor([[-1.0, -2.0]], requires_grad=True)
    loss = actor_loss(ret, torch.zeros(1, 2), torch.tensor(1.0), torch.ones(1, 2), torch.zeros(1, 2), logpi, 0.0,
                      "reinforce")
    assert float(loss.detach()) == pytest.approx((3.0 * 1.0 + -1.0 * 2.0) / 2)  # mean(-logpi * adv)
    loss.backward()
    torch.testing.assert_close(logpi.grad, torch.tensor([[-1.5, 0.5]]))  # raise log pi where adv > 0
    assert ret.grad is None or float(ret.grad.abs().sum()) == 0.0
    with pytest.raises(ValueError, match="logpi"):
        actor_loss(ret, ret, torch.tensor(1.0), ret, ret, None, 0.0, "reinforce")


# --------------------------------------------------------------------------------------------- imagination
def _filled(num_envs: int = 4, steps: int = 12, **kw):
    torch.manual_seed(0)
    alg = point_mass_dreamer(num_envs, **kw)
    env = PointMassEnv(num_envs, seed=0)
    obs = env.reset()
    with torch.no_grad():
        for _ in range(steps):
            a = alg.act(obs)
            obs, r, te, tr, info = env.step(a.clamp(-1, 1))
            alg.process_env_step(obs, r, te, tr, info)
    return alg, env, obs


def test_imagination_shapes_weights_and_reward_units():
    alg, _, _ = _filled()
    wm, cfg = alg.wm, ImaginationConfig(horizon=15)
    start = wm.rssm.initial(6)
    start_cont = torch.tensor([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    traj = imagine(wm, alg.cont_head, alg.actor, start, start_cont, cfg)
    f, a = wm.cfg.feat_dim, wm.cfg.action_dim
    assert traj.feat.shape == (16, 6, f) and traj.action.shape == (16, 6, a)
    assert traj.reward.shape == (15, 6) and traj.cont.shape == (16, 6) and traj.weight.shape == (16, 6)
    torch.testing.assert_close(traj.cont[0], start_cont)
    g = cfg.gamma
    assert g == pytest.approx(1 - 1 / 333)
    want = torch.cumprod(g * traj.cont, 0) / g
    torch.testing.assert_close(traj.weight, want)
    assert float(traj.weight[:, 2].abs().sum()) == 0.0  # a terminal start contributes nothing
    # the reward is the head's prediction in reward units (its normaliser applied backwards)
    heads = wm.heads
    raw = heads.norms["reward"].denormalize(heads.nets["reward"](traj.feat[1:])).squeeze(-1)
    torch.testing.assert_close(traj.reward, raw)


# the world model's representation (the encoder, the posterior, the decoder, the learned initial state): the
# imagined rollout starts from detached posterior states, so no loss of the actor-critic may have a path into it
_REPRESENTATION = ("encoder.", "rssm.obs_out.", "rssm.post_logits.", "rssm.init_deter", "decoder.")


def _record_loss_gradients(monkeypatch, alg) -> dict[str, dict[str, torch.Tensor | None]]:
    """Wrap the library's ``actor_loss`` / ``critic_loss`` so that ``train_step`` runs unchanged while every
    parameter's gradient of each loss (``torch.autograd.grad``, graph kept) is recorded: {"actor"|"critic":
    {"wm.<name>"|"cont.<name>"|"critic.<name>"|"actor.<name>": grad or None}}."""
    import dreamwarp.learn.algorithms.imagination as imag

    named = [(f"{tag}.{n}", p) for tag, mod in (("wm", alg.wm), ("cont", alg.cont_head), ("critic", alg.critic),
                                                ("actor", alg.actor)) for n, p in mod.named_parameters()]
    rec: dict[str, dict[str, torch.Tensor | None]] = {}

    def wrap(key, fn):
        def wrapped(*args, **kw):
            loss = fn(*args, **kw)
            grads = torch.autograd.grad(loss, [p for _, p in named], allow_unused=True, retain_graph=True)
            rec[key] = {n: g for (n, _), g in zip(named, grads)}
            return loss
        return wrapped

    monkeypatch.setattr(imag, "actor_loss", wrap("actor", imag.actor_loss))
    monkeypatch.setattr(imag, "critic_loss", wrap("critic", imag.critic_loss))
    return rec


def _reached(grads: dict[str, torch.Tensor | None], prefixes: tuple[str, ...]) -> list[str]:
    """Names under ``prefixes`` whose gradient is neither None nor all zero."""
    return [n for n, g in grads.items() if n.startswith(prefixes) and g is not None and float(g.abs().max()) > 0]


def _start_with_graph(alg):
    """Posterior start states [N] straight from the world model's filter, NOT detached (the batch's graph into the
    encoder and the posterior is kept), with their continuation flags [N]."""
    batch = alg.batch()
    alg.world_model_step(batch)  # one step: the reward head's output layer is no longer zero
    post, _ = alg.wm.observe(batch)
    start = post.map(lambda x: x.reshape(-1, *x.shape[2:]))
    assert _reached(dict(zip((f"wm.{n}" for n, _ in alg.wm.named_parameters()),
                             torch.autograd.grad(start.deter.sum(), list(alg.wm.parameters()), allow_unused=True,
                                                 retain_graph=True))), ("wm.encoder.",))  # the start has a graph
    return start, 1.0 - batch["is_terminal"].float().reshape(-1)


@pytest.mark.parametrize("actor_grad", ["backprop", "reinforce"])
def test_actor_gradients_never_reach_the_world_model_or_the_critic(monkeypatch, actor_grad):
    torch.manual_seed(0)
    alg, _, _ = _filled(imagination=ImaginationConfig(actor_grad=actor_grad))
    start, start_cont = _start_with_graph(alg)
    alg.wm.zero_grad(set_to_none=True)
    wm_before = copy.deepcopy(alg.wm.state_dict())
    cont_before = copy.deepcopy(alg.cont_head.state_dict())
    rec = _record_loss_gradients(monkeypatch, alg)
    alg.ac.train_step(start, start_cont)  # the library's own step, its losses recorded on the way
    g_actor, g_critic = rec["actor"], rec["critic"]
    wm_repr = tuple(f"wm.{p}" for p in _REPRESENTATION)
    assert _reached(g_actor, ("actor.",))
    if actor_grad == "reinforce":
        # -log pi(sg a) sg(adv) on sg(feat): the actor's loss has no path to any other parameter
        assert _reached(g_actor, ("wm.", "cont.", "critic.")) == []
    else:
        # dynamics backprop (v1 actor_grad_cont: backprop): the loss differentiates through the prior transition,
        # the reward head and the critic's value, but never into the representation or the continuation mode
        assert _reached(g_actor, wm_repr + ("cont.",)) == []
        assert _reached(g_actor, ("wm.rssm.img_in.",)) and _reached(g_actor, ("wm.heads.nets.reward.",))
        assert _reached(g_actor, ("critic.",))
    # the critic's loss reads sg(feat) and sg(R): it reaches the critic only
    assert _reached(g_critic, ("critic.",)) and _reached(g_critic, ("wm.", "cont.", "actor.")) == []
    # nothing of either loss was deposited on the world model or the continuation head, and they did not move
    assert [n for n, p in alg.wm.named_parameters() if p.grad is not None] == []
    assert [n for n, p in alg.cont_head.named_parameters() if p.grad is not None] == []
    for k, v in alg.wm.state_dict().items():
        assert torch.equal(v, wm_before[k]), k
    for k, v in alg.cont_head.state_dict().items():
        assert torch.equal(v, cont_before[k]), k
    # the gradients the optimisers stepped with are each loss's own (below the clip norm 100, so unscaled): the
    # critic's holds nothing of the actor's loss, the actor's nothing of the critic's
    for tag, mod, grads in (("critic", alg.critic, g_critic), ("actor", alg.actor, g_actor)):
        total = torch.sqrt(sum((g ** 2).sum() for n, g in grads.items() if n.startswith(f"{tag}.") and g is not None))
        assert float(total) < alg.ac.cfg.grad_clip
        for n, p in mod.named_parameters():
            want = grads[f"{tag}.{n}"]
            torch.testing.assert_close(p.grad, torch.zeros_like(p) if want is None else want, msg=f"{tag}.{n}")


def test_slow_critic_follows_with_fraction_002():
    alg, _, _ = _filled()
    _, post = alg.world_model_step(alg.batch())
    start = post.map(lambda x: x.reshape(-1, *x.shape[2:]))
    slow0 = [p.clone() for p in alg.ac.slow_critic.parameters()]
    alg.ac.train_step(start, torch.ones(start.deter.shape[0]))
    for s0, s, p in zip(slow0, alg.ac.slow_critic.parameters(), alg.critic.parameters()):
        torch.testing.assert_close(s, 0.98 * s0 + 0.02 * p)
    assert all(not p.requires_grad for p in alg.ac.slow_critic.parameters())


# --------------------------------------------------------------------------------------------- the loop
def test_records_cadence_and_metrics():
    # train_ratio 1 with batches of 4 x 8 = 32 sequence-steps: one update per 32 env-steps (8 steps of 4 envs)
    alg, _, _ = _filled(num_envs=4, steps=12)
    assert alg.replay.steps_added == 12
    rec = alg.replay.storage
    assert bool(rec["is_first"][:, 0].all()) and float(rec["prev_action"][:, 0].abs().sum()) == 0.0
    # a_{t-1} stored with o_t is the clamped action the actor drew at t-1
    assert float(rec["prev_action"].abs().max()) <= 1.0
    out = alg.update()
    assert alg.wm_updates == 1 and alg.ac.updates == 1 and alg.iteration == 1  # 48 env-steps: 1 update, credit 0.5
    for k in ("wm/loss", "wm/reward", "wm/cont", "wm/kl", "ac/actor", "ac/critic", "ac/return", "ac/return_scale"):
        assert k in out and torch.isfinite(out[k]), k
    assert "wm/privileged" not in out  # the Dreamer world model has only its reward head


def test_terminal_observations_are_recorded_with_is_terminal():
    alg, _, obs = _filled(num_envs=4, steps=2)
    before = alg.replay.count.clone()
    final = {k: v.clone() for k, v in obs.items()}
    done = torch.tensor([True, False, False, False])
    term = torch.tensor([True, False, False, False])
    alg.act(obs)
    alg.process_env_step(obs, torch.ones(4), term, done & ~term, {"final_obs": final})
    assert alg.replay.count.tolist() == [int(before[0]) + 2] + [int(c) + 1 for c in before[1:]]
    i = (int(alg.replay.ptr[0]) - 1) % alg.replay.capacity
    assert bool(alg.replay.storage["is_terminal"][0, i]) and float(alg.replay.storage["reward"][0, i]) == 1.0
    assert bool(alg.is_first[0]) and not bool(alg.is_first[1:].any())


def test_state_round_trip_continues_identically():
    alg, env, obs = _filled(num_envs=4, steps=12)
    alg.update()
    state = copy.deepcopy(alg.state_dict())
    env_state = env.state_dict()
    torch.manual_seed(1)
    a1 = [alg.act(obs)]
    out1 = alg.update()

    twin = point_mass_dreamer(4)
    twin.load_state_dict(state)
    env.load_state_dict(env_state)
    torch.manual_seed(1)
    a2 = [twin.act(obs)]
    out2 = twin.update()
    torch.testing.assert_close(a1[0], a2[0])
    assert out1.keys() == out2.keys()
    for k in out1:
        torch.testing.assert_close(out1[k], out2[k], msg=k)


def test_missing_groups_and_reward_head_are_refused():
    alg, _, obs = _filled(steps=1)
    with pytest.raises(KeyError, match="teacher"):
        alg.act({"student": obs["student"]})
    import dataclasses

    from dreamwarp.learn.algorithms.dreamer import Dreamer
    from dreamwarp.models.world_model import WorldModel

    wc = alg.wm.cfg
    no_reward = dataclasses.replace(wc, heads=dataclasses.replace(wc.heads, reward=False))
    with pytest.raises(ValueError, match="reward head"):
        Dreamer(WorldModel(no_reward), alg.cfg, 2)
