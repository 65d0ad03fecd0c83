# SPDX-License-Identifier: MIT
"""PPO pieces (docs/training.md#ppo): config values, actor-critic, bounds loss, clipping, timeout bootstrap."""

import math

import pytest
import torch

from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig, bound_loss
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

SMALL = ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,))


def test_teacher_defaults_from_the_reference():
    c = PPOConfig()
    assert (c.horizon, c.minibatch_size, c.mini_epochs, c.learning_rate) == (32, 16384, 6, 2e-5)
    assert (c.gamma, c.lam, c.clip, c.critic_coef, c.bounds_coef, c.entropy_coef) == (0.99, 0.95, 0.2, 5.0, 10.0, 0.0)
    assert not c.clip_value and c.max_grad_norm is None and c.normalize_advantage and c.actor_group == "teacher"
    s = PPOConfig.student()
    assert (s.horizon, s.minibatch_size) == (16, 8192)
    a = ActorCriticConfig()
    assert a.actor_hidden == (1024, 1024, 512) == a.critic_hidden and a.init_log_std == -2.9 and not a.learn_log_std


def test_actor_critic_fixed_std_and_separate_networks():
    ac = ActorCritic(5, 3, SMALL)
    assert "log_std" not in dict(ac.named_parameters()) and ac.std[0].item() == pytest.approx(math.exp(-2.9))
    actor_ids = {id(p) for p in ac.actor.parameters()}
    assert not actor_ids & {id(p) for p in ac.critic.parameters()}
    learned = ActorCritic(5, 3, ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,), learn_log_std=True))
    assert "log_std" in dict(learned.named_parameters())
    out = ac.act(torch.randn(4, 5))
    assert out.actions.shape == (4, 3) and out.value.shape == (4,) and out.log_prob.shape == (4,)
    assert torch.allclose(ac.act(torch.ones(2, 5), deterministic=True).actions, ac.mu(torch.ones(2, 5)))


def test_bound_loss_by_hand():
    mu = torch.tensor([[0.5, 1.5, -2.0], [1.0, -1.0, 0.0]])
    assert bound_loss(mu).tolist() == pytest.approx([0.25 + 1.0, 0.0])


def _const_critic(ac: ActorCritic, c: float) -> None:
    last = ac.critic[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.constant_(last.bias, c)


def test_truncated_steps_are_bootstrapped_terminated_are_not():
    ac = ActorCritic(2, 1, SMALL)
    _const_critic(ac, 3.0)
    ppo = PPO(ac, PPOConfig(horizon=1, minibatch_size=3, mini_epochs=1), num_envs=3)
    obs = {"teacher": torch.zeros(3, 2)}
    ppo.act(obs)
    terminated, truncated = torch.tensor([True, False, False]), torch.tensor([False, True, False])
    ppo.process_env_step(obs, torch.ones(3), terminated, truncated, {"final_obs": obs})
    assert ppo.storage["rewards"][0].tolist() == pytest.approx([1.0, 1.0 + 0.99 * 3.0, 1.0])
    assert ppo.storage["dones"][0].tolist() == [True, True, False]
    ppo.act(obs)
    with pytest.raises(KeyError, match="final_obs"):
        ppo.process_env_step(obs, torch.ones(3), terminated, truncated, {})
    with pytest.raises(KeyError, match="observation group 'teacher'"):
        ppo.act({"student": torch.zeros(3, 2)})


def test_clipped_surrogate_has_no_gradient_outside_the_trust_region():
    torch.manual_seed(0)
    ac = ActorCritic(2, 1, SMALL)
    ppo = PPO(ac, PPOConfig(horizon=1, minibatch_size=2, mini_epochs=1, critic_coef=0.0, bounds_coef=0.0), num_envs=2)
    obs, actions = torch.randn(2, 2), torch.randn(2, 1)
    log_prob, _, mu, _ = ac.evaluate(obs, actions)
    batch = {
        "obs": obs, "actions": actions, "mu": mu.detach(), "values": torch.zeros(2), "returns": torch.zeros(2),
        "advantages": torch.tensor([1.0, 1.0]), "log_probs": (log_prob - math.log(1.5)).detach(),  # ratio 1.5 > 1.2
    }
    loss, stats = ppo.minibatch_loss(batch)
    assert loss.item() == pytest.approx(-1.2, rel=1e-5) and stats["clip_frac"].item() == 1.0
    loss.backward()
    assert all(p.grad is None or torch.all(p.grad == 0) for p in ac.actor.parameters())
    # inside the region the surrogate is -A * ratio and has a gradient
    batch["log_probs"] = log_prob.detach()
    ac.zero_grad()
    loss, stats = ppo.minibatch_loss(batch)
    assert loss.item() == pytest.approx(-1.0, rel=1e-5) and stats["clip_frac"].item() == 0.0
    loss.backward()
    assert any(torch.any(p.grad != 0) for p in ac.actor.parameters())


def _fixed_policy(mu: list[float], value: float) -> ActorCritic:
    """mu(obs) = ``mu`` and value(obs) = ``value`` for every observation (zero last-layer weights)."""
    ac = ActorCritic(3, len(mu), SMALL)
    with torch.no_grad():
        ac.actor[-1].weight.zero_()
        ac.actor[-1].bias.copy_(torch.tensor(mu))
    _const_critic(ac, value)
    return ac


def _hand_batch(ac: ActorCritic, ratios: list[float]) -> dict[str, torch.Tensor]:
    """Four samples whose new/old probability ratios are ``ratios``; old log-probs from the Gaussian density by hand."""
    mu = torch.tensor([1.5, -1.2])
    actions = torch.tensor([[1.4, -1.2], [1.6, -1.0], [1.5, -1.3], [1.45, -1.25]])
    sigma = math.exp(-2.9)
    log_prob = (-((actions - mu) ** 2) / (2 * sigma**2) - math.log(sigma) - 0.5 * math.log(2 * math.pi)).sum(-1)
    return {"obs": torch.randn(4, 3) * 3, "actions": actions, "mu": (mu + torch.tensor([0.01, 0.0])).expand(4, 2),
            "values": torch.tensor([1.8, 2.5, 2.0, 1.0]), "returns": torch.tensor([1.0, 3.0, 0.0, 4.0]),
            "advantages": torch.tensor([1.0, -1.0, 2.0, -0.5]), "log_probs": log_prob - torch.log(torch.tensor(ratios))}


def test_loss_parts_against_hand_computed_values():
    """mu = (1.5, -1.2), value 2 everywhere; ratios 0.5, 1, 1.1, 1.5 with advantages 1, -1, 2, -0.5 (D.7)."""
    torch.manual_seed(1)
    ac = _fixed_policy([1.5, -1.2], 2.0)
    ppo = PPO(ac, PPOConfig(horizon=1, minibatch_size=4, mini_epochs=1), num_envs=4)
    loss, s = ppo.minibatch_loss(_hand_batch(ac, [0.5, 1.0, 1.1, 1.5]))
    # actor: mean of max(-A r, -A clip(r, 0.8, 1.2)) = mean(-0.5, 1, -2.2, 0.75)
    assert s["actor_loss"].item() == pytest.approx(-0.2375, abs=1e-5)
    # critic (no value clipping): mean((R - 2)^2) over R = 1, 3, 0, 4
    assert s["critic_loss"].item() == pytest.approx(2.5, abs=1e-5)
    # bounds: (1.5 - 1)^2 + (-1.2 + 1)^2 per sample
    assert s["bounds_loss"].item() == pytest.approx(0.29, abs=1e-5)
    assert loss.item() == pytest.approx(-0.2375 + 5.0 * 2.5 + 10.0 * 0.29, abs=1e-4)
    assert s["clip_frac"].item() == 0.5  # ratios 0.5 and 1.5 lie outside 1 +- 0.2
    assert s["kl"].item() == pytest.approx(0.01**2 / (2 * math.exp(-5.8)), rel=1e-4)  # mean shift 0.01 in one dim
    assert s["entropy"].item() == pytest.approx(2 * (0.5 + 0.5 * math.log(2 * math.pi) - 2.9), rel=1e-5)
    # gradients by hand, with the value moved to 3: d loss / d critic bias = 5 * mean(2 (3 - R))
    ac2 = _fixed_policy([1.5, -1.2], 3.0)
    loss2, _ = PPO(ac2, PPOConfig(horizon=1, minibatch_size=4, mini_epochs=1), num_envs=4).minibatch_loss(
        _hand_batch(ac2, [0.5, 1.0, 1.1, 1.5]))
    loss2.backward()
    assert ac2.critic[-1].bias.grad.item() == pytest.approx(5.0 * 2 * (2 + 0 + 3 - 1) / 4, rel=1e-5)
    # actor bias: the bounds term 10 * 2 * excess = (10, -4) plus the surrogate's
    torch.testing.assert_close(ac2.actor[-1].bias.grad, torch.tensor([10.0, -4.0]) + _actor_grad_by_hand(), rtol=1e-4, atol=1e-4)


def _actor_grad_by_hand() -> torch.Tensor:
    """d actor_loss / d mu of the hand batch: -A r (a - mu) / sigma^2 / 4 for each sample whose unclipped term is
    the max (all four here: r = 0.5 with A > 0 and r = 1.5 with A < 0 are the pessimistic side); none else."""
    mu = torch.tensor([1.5, -1.2])
    sigma2 = math.exp(-5.8)
    g = torch.zeros(2)
    for a, adv, r in (((1.4, -1.2), 1.0, 0.5), ((1.6, -1.0), -1.0, 1.0), ((1.5, -1.3), 2.0, 1.1), ((1.45, -1.25), -0.5, 1.5)):
        assert -adv * r >= -adv * min(max(r, 0.8), 1.2)
        g += -adv * r * (torch.tensor(a) - mu) / sigma2 / 4
    return g


def test_value_clipping_by_hand():
    ac = _fixed_policy([0.0, 0.0], 2.0)
    ppo = PPO(ac, PPOConfig(horizon=1, minibatch_size=4, mini_epochs=1, clip_value=True), num_envs=4)
    _, s = ppo.minibatch_loss(_hand_batch(ac, [1.0, 1.0, 1.0, 1.0]))
    # v_clip = old + clamp(2 - old, +-0.2) = 2.0, 2.3, 2.0, 1.2; max of the squared errors: 1, 1, 4, 7.84
    assert s["critic_loss"].item() == pytest.approx((1 + 1 + 4 + 7.84) / 4, abs=1e-5)
    assert s["bounds_loss"].item() == 0.0


def test_separate_critic_group_gets_its_own_normalizer():
    ac = ActorCritic(2, 1, SMALL, critic_obs_dim=4)
    ppo = PPO(ac, PPOConfig(horizon=1, minibatch_size=2, mini_epochs=1, critic_group="privileged"), num_envs=2)
    obs = {"teacher": torch.ones(2, 2), "privileged": torch.full((2, 4), 7.0)}
    ppo.act(obs)
    assert torch.allclose(ac.critic_normalizer.mean.float(), torch.full((4,), 7.0), atol=1e-3)
    assert torch.allclose(ac.actor_normalizer.mean.float(), torch.ones(2), atol=1e-3)
    assert ppo.storage["critic_obs"].shape == (1, 2, 4)
