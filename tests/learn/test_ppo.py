# SPDX-License-Identifier: MIT
"""PPO pieces (REFERENCE.md D.7): config values, actor-critic, bounds loss, clipping, timeout bootstrap."""

import math

import pytest
import torch

from dreamwarp.learn.actor_critic import ActorCritic, ActorCriticConfig
from dreamwarp.learn.ppo import PPO, PPOConfig, bound_loss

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


def test_loss_is_the_weighted_sum_of_its_parts():
    torch.manual_seed(1)
    ac = ActorCritic(3, 2, SMALL)
    ppo = PPO(ac, PPOConfig(horizon=1, minibatch_size=4, mini_epochs=1), num_envs=4)
    obs, actions = torch.randn(4, 3) * 3, torch.randn(4, 2) * 2
    log_prob, _, mu, _ = ac.evaluate(obs, actions)
    batch = {"obs": obs, "actions": actions, "mu": mu.detach(), "values": torch.zeros(4), "returns": torch.randn(4),
             "advantages": torch.randn(4), "log_probs": log_prob.detach() + 0.1}
    loss, s = ppo.minibatch_loss(batch)
    assert loss.item() == pytest.approx((s["actor_loss"] + 5.0 * s["critic_loss"] + 10.0 * s["bounds_loss"]).item(), rel=1e-5)


def test_separate_critic_group_gets_its_own_normalizer():
    ac = ActorCritic(2, 1, SMALL, critic_obs_dim=4)
    ppo = PPO(ac, PPOConfig(horizon=1, minibatch_size=2, mini_epochs=1, critic_group="privileged"), num_envs=2)
    obs = {"teacher": torch.ones(2, 2), "privileged": torch.full((2, 4), 7.0)}
    ppo.act(obs)
    assert torch.allclose(ac.critic_normalizer.mean.float(), torch.full((4,), 7.0), atol=1e-3)
    assert torch.allclose(ac.actor_normalizer.mean.float(), torch.ones(2), atol=1e-3)
    assert ppo.storage["critic_obs"].shape == (1, 2, 4)
