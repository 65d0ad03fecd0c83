# SPDX-License-Identifier: MIT
"""Bootstrapping and GAE with non-finite terminal observations: an env whose failed (terminated) envs
report NaN / Inf final observations must train exactly as the same env with finite ones, for PPO and
for the distillation learner (the generalist's)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the toy env lives beside the tests (import-mode=importlib)
from point_mass_env import PointMassEnv  # noqa: E402

from dreamwarp.learn.algorithms.distillation import (  # noqa: E402
    Distillation,
    DistillationConfig,
    TeacherEnsemble,
)
from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig  # noqa: E402
from dreamwarp.learn.algorithms.rollout_storage import RolloutStorage  # noqa: E402
from dreamwarp.learn.runners.on_policy import (  # noqa: E402
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig  # noqa: E402

NET = ActorCriticConfig(actor_hidden=(16,), critic_hidden=(16,), activation="elu", init_log_std=-0.7)
N, H = 16, 8


class FailingEnv(PointMassEnv):
    """The point-mass env with failures and timeouts on a fixed schedule; the final observations of the
    failed envs are ``poison`` (NaN / Inf: what a diverged simulation reports) or a finite stand-in."""

    def __init__(self, poison: float) -> None:
        super().__init__(N, seed=0, episode_length=5, num_specialists=2)
        self.poison, self.count = poison, 0

    def step(self, actions: torch.Tensor):
        obs, reward, terminated, truncated, info = super().step(actions)
        self.count += 1
        fail = (torch.arange(N) + self.count) % 3 == 0  # a third of the envs fail at every step
        terminated = fail & ~truncated
        for k, v in info["final_obs"].items():
            if v.is_floating_point():
                v[terminated] = self.poison
        return obs, reward, terminated, truncated, info


def _run(algorithm: str, poison: float) -> tuple[OnPolicyRunner, RolloutStorage]:
    seed_everything(0)
    env = FailingEnv(poison)
    if algorithm == "ppo":
        alg = PPO(ActorCritic(6, 2, NET), PPOConfig(horizon=H, minibatch_size=32, mini_epochs=2, learning_rate=1e-3), N)
    else:
        teachers = TeacherEnsemble([ActorCritic(6, 2, NET), ActorCritic(6, 2, NET)])
        cfg = DistillationConfig(schedule="intermimic", critic_start=0, actor_start=0, ev_start=0, win_streak=0,
                                 beta_start=0, beta_decay=2,
                                 ppo=PPOConfig.student(horizon=H, minibatch_size=32, mini_epochs=2, learning_rate=1e-3))
        alg = Distillation(ActorCritic(8, 2, NET), teachers, cfg, N)
    runner = OnPolicyRunner(env, alg, RunnerConfig(seed=0, progress_bar=False, tensorboard=False))
    kept: dict[str, torch.Tensor] = {}
    update = alg.update

    def keep_then_update():  # the batch as the update sees it
        kept.update({k: v.clone() for k, v in alg.storage.data.items()})
        return update()

    alg.update = keep_then_update
    runner.learn(3)
    return runner, kept


@pytest.mark.parametrize("algorithm", ["ppo", "distillation"])
@pytest.mark.parametrize("poison", [float("nan"), float("inf")])
def test_non_finite_terminal_observations_change_nothing(algorithm, poison, one_torch_thread):
    bad, bad_batch = _run(algorithm, poison)
    good, good_batch = _run(algorithm, 123.0)
    assert bad_batch["dones"].any() and (bad_batch["dones"].sum() < bad_batch["dones"].numel())
    for k in ("rewards", "returns", "advantages", "values"):
        assert torch.isfinite(bad_batch[k]).all(), k
        assert torch.equal(bad_batch[k], good_batch[k]), k
    for (name, a), b in zip(bad.alg.policy.state_dict().items(), good.alg.policy.state_dict().values()):
        assert torch.isfinite(a).all() and torch.equal(a, b), name
    assert all(all(v == v for v in h.values()) for h in bad.history)  # no NaN in any logged statistic


def test_bootstrap_adds_discounted_value_only_where_truncated():
    """r + gamma V(final) for truncated rows (independent evaluation of the critic), r elsewhere, even
    where the final observation is non-finite."""
    seed_everything(0)
    ppo = PPO(ActorCritic(6, 2, NET), PPOConfig(horizon=H, minibatch_size=32), 4)
    final = torch.randn(4, 6)
    final[1] = float("nan")  # a failed env
    final[3, 2] = float("-inf")
    reward = torch.tensor([0.5, 0.25, 1.0, 0.0])
    truncated = torch.tensor([True, False, False, True])
    r = ppo.bootstrap_reward(reward, truncated, {"final_obs": {"teacher": final}})
    with torch.no_grad():
        v = ppo.policy.value(torch.nan_to_num(final, nan=0.0, posinf=0.0, neginf=0.0))
    expected = torch.tensor([0.5 + 0.99 * float(v[0]), 0.25, 1.0, 0.0 + 0.99 * float(v[3])])
    torch.testing.assert_close(r, expected)


def test_gae_ignores_non_finite_values_past_an_episode_end():
    """GAE by hand on two envs; a NaN last value of an env whose last step ended its episode changes nothing."""
    s = RolloutStorage(2, 3, 1, 1)
    rewards = torch.tensor([[1.0, 0.5], [0.0, 1.0], [2.0, 0.25]])
    values = torch.tensor([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    dones = torch.tensor([[False, False], [True, False], [False, True]])
    for t in range(3):
        s.add(rewards=rewards[t], values=values[t], dones=dones[t])
    s.compute_returns(torch.tensor([0.7, float("nan")]), gamma=0.9, lam=0.5)
    g, lam = 0.9, 0.5
    # env 0: step 1 ends an episode; env 1: step 2 ends it (its NaN bootstrap value is past the end)
    d2 = [2.0 + g * 0.7 - 0.5, 0.25 - 0.6]
    d1 = [0.0 - 0.3, 1.0 + g * 0.6 - 0.4]
    d0 = [1.0 + g * 0.3 - 0.1, 0.5 + g * 0.4 - 0.2]
    a2 = d2
    a1 = [d1[0], d1[1] + g * lam * a2[1]]
    a0 = [d0[0] + g * lam * a1[0], d0[1] + g * lam * a1[1]]
    torch.testing.assert_close(s["advantages"], torch.tensor([a0, a1, a2]))
    torch.testing.assert_close(s["returns"], torch.tensor([a0, a1, a2]) + values)
