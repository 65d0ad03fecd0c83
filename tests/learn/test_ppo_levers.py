# SPDX-License-Identifier: MIT
"""PPO update levers (docs/training.md#ppo) on the CPU: the fused Adam equals the default one, the bfloat16 autocast
forward stays within a stated tolerance of float32, and a whole iteration (normaliser updates included) makes no
host synchronisation."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch

from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig, fused_adam_supported
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

OBS, ACT, ENVS = 48, 12, 8
CFG = PPOConfig(horizon=4, minibatch_size=16, mini_epochs=2, learning_rate=1e-3, actor_group="x")


def _policy(seed: int = 0, hidden: tuple[int, ...] = (64, 64)) -> ActorCritic:
    torch.manual_seed(seed)
    return ActorCritic(OBS, ACT, ActorCriticConfig(actor_hidden=hidden, critic_hidden=hidden))


def _collect(alg: PPO, seed: int = 0) -> None:
    """One horizon of transitions from fixed random observations, rewards and episode ends."""
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)  # the policy samples with the global generator
    obs = {"x": 2.0 * torch.randn(ENVS, OBS, generator=g) + 1.0}
    for _ in range(alg.horizon):
        alg.act(obs)
        nxt = {"x": 2.0 * torch.randn(ENVS, OBS, generator=g) + 1.0}
        done = torch.rand(ENVS, generator=g) < 0.2
        alg.process_env_step(nxt, torch.rand(ENVS, generator=g), done & (torch.rand(ENVS, generator=g) < 0.5),
                             done, {"final_obs": nxt})
        obs = nxt
    alg.compute_returns(obs)


def test_fused_adam_equals_the_default_over_updates():
    assert fused_adam_supported("cpu") and fused_adam_supported("cuda")
    plain = PPO(_policy(), CFG, ENVS)
    fused = PPO(_policy(), dataclasses.replace(CFG, fused_optimizer=True), ENVS)
    assert fused.optimizer.defaults["fused"] and not plain.optimizer.defaults.get("fused")
    for it in range(3):  # 3 iterations x 2 mini-epochs x 2 minibatches = 12 Adam steps
        for alg in (plain, fused):
            _collect(alg, seed=it)
            alg.update()
    moved, init = 0.0, _policy().state_dict()
    for (name, a), b in zip(plain.policy.named_parameters(), fused.policy.parameters()):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6, msg=name)
        moved = max(moved, float((a.detach() - init[name]).abs().max()))
    assert moved > 1e-3  # the parameters did move: the comparison is not of two untouched copies
    sa, sb = plain.optimizer.state_dict()["state"], fused.optimizer.state_dict()["state"]
    for k in sa:
        torch.testing.assert_close(sb[k]["exp_avg_sq"], sa[k]["exp_avg_sq"], rtol=1e-4, atol=1e-9)
    # the state of one loads into the other (a run may switch the lever on resume)
    again = PPO(_policy(), dataclasses.replace(CFG, fused_optimizer=True), ENVS)
    again.load_state_dict(plain.state_dict())
    _collect(again, 5)
    again.update()


def test_bf16_autocast_forward_is_within_tolerance_of_fp32():
    """The update's forward with the hidden layers in bfloat16 (256-wide MLPs, 12 actions, seeds 0-2 measured: mu
    within 1.1-1.3e-3 of float32 at a scale of 0.3, values 0.9-1.1e-3, log-probabilities 0.07-0.08 nats, the loss 4e-4
    relative, gradient cosine 0.9993-0.9998). Tolerances: mu and value 5e-3, log-prob 0.3 nats, loss 5e-3 relative,
    cosine > 0.995. At the default sizes (3198 -> [1024, 1024, 512] -> 153, sigma 0.055) the log-probabilities move by
    up to 0.12 nats, so the PPO ratio of an unchanged policy spans 0.89-1.13: a lever to measure, not a default."""
    policy = _policy(hidden=(256, 256))
    ref = PPO(policy, CFG, ENVS)
    _collect(ref)  # also updates the observation normaliser: copy the policy after it
    low = PPO(copy.deepcopy(policy), dataclasses.replace(CFG, autocast_bf16=True), ENVS)
    batch = next(iter(ref.storage.minibatches(32, 1, torch.Generator().manual_seed(0))))
    out_ref = ref.evaluate_batch(batch["obs"], batch["actions"])
    out_low = low.evaluate_batch(batch["obs"], batch["actions"])
    assert all(t.dtype == torch.float32 for t in out_low)
    (lp_r, v_r, mu_r, _), (lp_l, v_l, mu_l, _) = out_ref, out_low
    assert not torch.equal(mu_l, mu_r)  # the autocast path did run in lower precision
    assert (mu_l - mu_r).abs().max() < 5e-3
    assert (v_l - v_r).abs().max() < 5e-3
    assert (lp_l - lp_r).abs().max() < 0.3
    grads = []
    for alg in (ref, low):
        alg.optimizer.zero_grad()
        loss, _ = alg.minibatch_loss(batch)
        loss.backward()
        grads.append((float(loss), torch.cat([p.grad.flatten() for p in alg.policy.parameters() if p.grad is not None])))
    (l_r, g_r), (l_l, g_l) = grads
    assert abs(l_l - l_r) < 5e-3 * abs(l_r)
    assert torch.nn.functional.cosine_similarity(g_r, g_l, dim=0) > 0.995
    with pytest.raises(ValueError, match="autocast_bf16 needs an ActorCritic"):
        PPO(torch.nn.Linear(3, 3), dataclasses.replace(CFG, autocast_bf16=True), ENVS)  # type: ignore[arg-type]


@pytest.mark.parametrize("fused", [False, True])
def test_iteration_makes_no_host_sync(no_host_sync, fused):
    """act (with the running normaliser updates), process_env_step and compute_returns read no device data on the host;
    nor does the update with the levers on (fused Adam keeps its step counters on the device). The default Adam reads
    its step counters with ``.item()``: host tensors on a GPU too (no device sync), but the CPU guard cannot tell them
    apart, so its update runs outside the guard."""
    alg = PPO(_policy(), dataclasses.replace(CFG, fused_optimizer=fused, autocast_bf16=fused), ENVS)
    _collect(alg)
    alg.update()  # Adam creates its state at its first step
    before = alg.policy.actor_normalizer.count.clone()
    with no_host_sync():
        _collect(alg, seed=1)
        if fused:
            stats = alg.update()
    if not fused:
        stats = alg.update()
    assert alg.policy.actor_normalizer.count > before + ENVS * CFG.horizon - 1  # the normaliser took every row
    assert torch.isfinite(stats["actor_loss"]) and torch.isfinite(stats["critic_loss"])
