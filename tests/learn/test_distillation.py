# SPDX-License-Identifier: MIT
"""Distillation (docs/training.md#generalist-distillation): beta schedule, batched teachers with their own normalisers, a student
matching two specialist teachers on the point-mass toy env, and the InterMimic loss phases."""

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
from dreamwarp.learn.algorithms.ppo import PPOConfig  # noqa: E402
from dreamwarp.learn.runners.checkpoint import save_checkpoint  # noqa: E402
from dreamwarp.learn.runners.on_policy import (  # noqa: E402
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig  # noqa: E402

LINEAR = ActorCriticConfig(actor_hidden=(), critic_hidden=(8,))


def _true_gain(sign: float) -> torch.Tensor:
    """mu = 2 (sign * goal - pos) - vel on obs [pos, vel, goal]."""
    w = torch.zeros(2, 6)
    for i in range(2):
        w[i, i], w[i, 2 + i], w[i, 4 + i] = -2.0, -1.0, 2.0 * sign
    return w


def _linear_teacher(sign: float, mean: torch.Tensor, var: float) -> ActorCritic:
    """A teacher whose normaliser has non-trivial statistics and whose mu is exactly the true controller."""
    t = ActorCritic(6, 2, LINEAR)
    t.actor_normalizer.mean.copy_(mean.double())
    t.actor_normalizer.var.fill_(var)
    w = _true_gain(sign)
    with torch.no_grad():
        t.actor[0].weight.copy_(w * (var + 1e-5) ** 0.5)
        t.actor[0].bias.copy_(w @ mean)
    return t


def _teachers() -> list[ActorCritic]:
    return [_linear_teacher(1.0, torch.tensor([0.1, -0.2, 0.0, 0.0, 0.3, 0.1]), 4.0),
            _linear_teacher(-1.0, torch.tensor([-0.5, 0.4, 0.1, 0.0, 0.0, -0.3]), 9.0)]


def test_beta_schedule():
    c = DistillationConfig()
    assert [c.beta(i) for i in (0, 500, 3000, 5500, 9000)] == [1.0, 1.0, 0.5, 0.0, 0.0]
    with pytest.raises(ValueError, match="schedule"):
        DistillationConfig(schedule="nope")


def test_teacher_ensemble_picks_each_envs_teacher_with_its_normalizer(tmp_path):
    teachers = _teachers()
    ens = TeacherEnsemble(teachers)
    obs = torch.randn(6, 6)
    index = torch.tensor([0, 1, 1, 0, 1, 0])
    mu = ens(obs, index)
    for i in range(6):
        assert torch.allclose(mu[i], teachers[int(index[i])].mu(obs[i : i + 1])[0], atol=1e-5)
        assert torch.allclose(mu[i], _true_gain(1.0 if index[i] == 0 else -1.0) @ obs[i], atol=1e-4)
    m, a = ens.act(obs * 10, index)
    assert a.abs().max() <= 1.0 and m.abs().max() > 1.0  # teacher actions are clamped samples
    # the same ensemble from runner-style checkpoints
    paths = []
    for k, t in enumerate(teachers):
        paths.append(save_checkpoint(tmp_path / f"t{k}.pt", {"algorithm": {"policy": t.state_dict()}}))
    again = TeacherEnsemble.from_checkpoints(paths, 6, 2, LINEAR)
    assert torch.allclose(again(obs, index), mu)


def test_student_matches_two_specialist_teachers(one_torch_thread):
    seed_everything(0)
    env = PointMassEnv(64, seed=0, num_specialists=2)
    student = ActorCritic(8, 2, ActorCriticConfig(actor_hidden=(64, 64), critic_hidden=(16,), activation="elu"))
    cfg = DistillationConfig(
        beta_start=0, beta_decay=10,  # teacher-driven at first, student-driven from iteration 10
        ppo=PPOConfig(horizon=16, minibatch_size=256, mini_epochs=4, learning_rate=2e-3),
    )
    alg = Distillation(student, TeacherEnsemble(_teachers()), cfg, env.num_envs)
    hist = OnPolicyRunner(env, alg, RunnerConfig(progress_bar=False)).learn(25)  # ~3 s
    assert hist[0]["loss/beta"] == 1.0 and hist[-1]["loss/beta"] == 0.0
    assert hist[-1]["loss/expert_loss"] < 0.05 * hist[0]["loss/expert_loss"], (hist[0], hist[-1])

    # held-out states: the student's mean action follows each env's own specialist
    obs = env.reset()
    with torch.no_grad():
        t_mu = alg.teachers(obs["teacher"], obs["specialist"])
        s_mu = student.mu(obs["student"])
    err = ((s_mu - t_mu) ** 2).sum(-1).mean()
    assert err < 0.05 * (t_mu**2).sum(-1).mean(), err
    # and it controls like them: the last (student-driven) iterations earn what teacher-driven ones did
    teacher_driven = sum(h["reward/mean_step"] for h in hist[:5]) / 5
    student_driven = sum(h["reward/mean_step"] for h in hist[-5:]) / 5
    assert student_driven > 0.8 * teacher_driven, (teacher_driven, student_driven)


def test_intermimic_phases():
    torch.manual_seed(0)
    student = ActorCritic(8, 2, ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,)))
    cfg = DistillationConfig(schedule="intermimic", critic_start=1, critic_ramp=2, actor_start=2, ev_start=100,
                             ppo=PPOConfig(horizon=1, minibatch_size=4, mini_epochs=1))
    alg = Distillation(student, TeacherEnsemble(_teachers()), cfg, 4)
    obs, actions = torch.randn(4, 8), torch.randn(4, 2)
    log_prob, _, mu, _ = student.evaluate(obs, actions)
    batch = {"obs": obs, "actions": actions, "log_probs": log_prob.detach(), "mu": mu.detach(),
             "values": torch.zeros(4), "returns": torch.randn(4), "advantages": torch.randn(4),
             "teacher_mu": torch.randn(4, 2), "teacher_driven": torch.tensor([1.0, 0.0, 0.0, 0.0])}
    e = ((mu - batch["teacher_mu"]) ** 2).sum(-1).mean().item()
    alg.iteration = 1  # imitation only
    loss, s = alg.minibatch_loss(batch)
    assert set(s) == {"expert_loss"} and loss.item() == pytest.approx(e, rel=1e-5)
    alg.iteration = 2  # critic ramps in: min((2 - 1) / 2, 1) = 0.5
    loss, s = alg.minibatch_loss(batch)
    assert loss.item() == pytest.approx(0.5 * 5 * s["critic_loss"].item() + e, rel=1e-5)
    alg.iteration, alg.win_streak, alg.actor_updates = 3, 3, 2000  # actor phase, halfway through its ramp
    loss, s = alg.minibatch_loss(batch)
    want = 0.5 * s["actor_loss"] + 5 * s["critic_loss"] + 10 * s["bounds_loss"] + e * 0.5
    assert loss.item() == pytest.approx(want.item(), rel=1e-5) and alg.actor_updates == 2001
    # PPO terms use student-driven samples only: changing the teacher-driven row's advantage changes nothing
    batch["advantages"][0] = 100.0
    _, s2 = alg.minibatch_loss(batch)
    assert s2["actor_loss"].item() == pytest.approx(s["actor_loss"].item(), rel=1e-6)
