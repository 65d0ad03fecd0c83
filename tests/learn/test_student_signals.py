# SPDX-License-Identifier: MIT
"""The student's training signals and the direct students' feature source (docs/student.md#direct-visual-students) on the fake env:
RL only reads no teacher action (perturbing the teacher's means leaves the update unchanged; it does change a
DAgger + RL update) and drives every env itself; DAgger only has no PPO term (perturbing advantages and returns
leaves the update unchanged, its loss is the action-matching error by hand); a direct student's phi is the image,
its encoder trains, it has no world model to step, and its algorithm state round-trips."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the fake env lives beside the tests (import-mode=importlib)
from student_fake_env import StudentFakeEnv, linear_teacher  # noqa: E402

from dreamwarp.learn.algorithms.distillation import TeacherEnsemble  # noqa: E402
from dreamwarp.learn.algorithms.image_features import ImageFeatures  # noqa: E402
from dreamwarp.learn.algorithms.ppo import PPOConfig  # noqa: E402
from dreamwarp.learn.algorithms.rl_schedule import RLCoefSchedule  # noqa: E402
from dreamwarp.learn.algorithms.student_distillation import (  # noqa: E402
    StudentDistillation,
    StudentDistillationConfig,
)
from dreamwarp.learn.runners.on_policy import seed_everything  # noqa: E402
from dreamwarp.learn.world_model.online import OnlineWMConfig  # noqa: E402
from dreamwarp.models.direct_student import DirectStudentPolicy, direct_policy_config  # noqa: E402
from dreamwarp.models.image_encoders import ImageEncoderConfig  # noqa: E402
from dreamwarp.models.student_policy import StudentPolicy, StudentPolicyConfig  # noqa: E402
from dreamwarp.models.wm_config import preset  # noqa: E402
from dreamwarp.models.world_model import WorldModel  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY_POLICY = {"proprio_dim": 8, "goal_horizons": 2, "goal_per_horizon": 2, "goal_object_start": 0, "goal_object_dim": 2,
               "prop_hidden": (32,), "token_dim": 16, "heads": 2, "ff_dim": 32, "actor_hidden": (32,),
               "critic_hidden": (32,), "action_dim": 4, "dropout": 0.0}
ENC = ImageEncoderConfig(image_size=16, cnn_out=32)  # the fake env's 2 x 16 x 16 images


def _make(features: str = "cnn", signal: str = "dagger+rl", n: int = 8, horizon: int = 4,
          seed: int = 0) -> tuple[StudentFakeEnv, StudentDistillation]:
    seed_everything(seed)
    cfg = StudentDistillationConfig(
        ppo=PPOConfig(horizon=horizon, minibatch_size=n * horizon, mini_epochs=2, learning_rate=1e-3),
        rl=RLCoefSchedule(warmup=0, ramp=1), signal=signal,
        wm=OnlineWMConfig(warmup_env_steps=2 * n, updates_per_iteration=1, freeze_head_normalizers="first_update"))
    ens = TeacherEnsemble([linear_teacher(1.0)])
    if features == "wm":
        wm_cfg = preset("tiny")
        pol = StudentPolicy(StudentPolicyConfig.for_world_model(wm_cfg, **TINY_POLICY))
        alg = StudentDistillation(pol, WorldModel(wm_cfg), ens, cfg, n)
    else:
        pol = DirectStudentPolicy(direct_policy_config(StudentPolicyConfig(**TINY_POLICY), features, ENC), features, ENC)
        alg = StudentDistillation(pol, None, ens, cfg, n)
    return StudentFakeEnv(n, seed=seed), alg


def _rollout(env: StudentFakeEnv, alg: StudentDistillation, obs: dict, roles: list | None = None) -> dict:
    alg.eval_mode()
    torch.manual_seed(1)
    with torch.no_grad():
        for _ in range(alg.horizon):
            a = alg.act(obs)
            if roles is not None:
                roles.append(alg.pcg.teacher_driven.clone())
            obs, r, term, trunc, info = env.step(a.clamp(-1, 1))
            alg.process_env_step(obs, r, term, trunc, info)
        alg.compute_returns(obs)
    return obs


def _params(alg: StudentDistillation) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in alg.policy.parameters()])


def _update_with(features: str, signal: str, perturb: dict[str, float]) -> tuple[torch.Tensor, dict, list]:
    """Policy parameters after one rollout + update, with storage fields shifted by ``perturb`` before the update."""
    env, alg = _make(features, signal)
    roles: list = []
    _rollout(env, alg, env.reset(), roles)
    g = torch.Generator().manual_seed(7)
    for name, scale in perturb.items():
        x = alg.storage[name]
        x.add_(scale * torch.randn(x.shape, generator=g))
    alg.train_mode()
    stats = alg.update()
    return _params(alg), stats, roles


@pytest.mark.parametrize("features", ["cnn", "wm"])
def test_rl_only_reads_no_teacher_action(features):
    base, stats, roles = _update_with(features, "rl", {})
    moved, _, _ = _update_with(features, "rl", {"teacher_mu": 5.0})
    torch.testing.assert_close(moved, base, rtol=0, atol=0)  # the teacher's means never reach the loss
    assert not any(bool(r.any()) for r in roles)  # every env student-driven from the first step
    assert float(stats["c_rl"]) == 1.0 and float(stats["latent_loss"]) == 0.0
    assert "ppo_loss" in stats and float(stats["loss"]) == pytest.approx(float(stats["c_rl"] * stats["ppo_loss"]),
                                                                          rel=1e-5)
    # the control: the same perturbation moves a DAgger + RL update
    d_base, _, _ = _update_with(features, "dagger+rl", {})
    d_moved, _, _ = _update_with(features, "dagger+rl", {"teacher_mu": 5.0})
    assert not torch.allclose(d_moved, d_base)


def test_dagger_only_has_no_ppo_term():
    base, stats, roles = _update_with("cnn", "dagger", {})
    moved, _, _ = _update_with("cnn", "dagger", {"advantages": 3.0, "returns": 3.0})
    torch.testing.assert_close(moved, base, rtol=0, atol=0)  # no actor, critic or bound term
    assert "ppo_loss" not in stats and float(stats["c_rl"]) == 0.0
    assert any(bool(r.any()) for r in roles)  # PCG roles: teacher-driven envs from rho_init 0.8
    # control: DAgger + RL (c_RL > 0 after the 1-iteration ramp) does read the advantages
    env, alg = _make("cnn", "dagger+rl")
    assert alg.rl_coef(5) > 0.0 and _make("cnn", "dagger")[1].rl_coef(10_000) == 0.0
    # the loss is the action-matching error by hand (dropout 0: the deterministic mean)
    env, alg = _make("cnn", "dagger")
    _rollout(env, alg, env.reset())
    batch = {k: alg.storage[k].flatten(0, 1) for k in ("obs", "teacher_mu")}
    loss, parts = alg.minibatch_loss(batch)
    with torch.no_grad():
        want = ((alg.policy.mu(batch["obs"]) - batch["teacher_mu"]) ** 2).sum(-1).mean()
    assert float(loss.detach()) == pytest.approx(float(want), rel=1e-6) and set(parts) == {"action_loss", "latent_loss", "loss"}


def test_direct_student_reads_the_image_and_trains_its_encoder():
    env, alg = _make("cnn", "dagger+rl")
    assert isinstance(alg.wm, ImageFeatures) and alg.direct and "deter" not in alg._extra_fields()
    obs = env.reset()
    phi = alg.wm.observe(obs)
    torch.testing.assert_close(phi, obs["image"].flatten(1), rtol=0, atol=0)
    _rollout(env, alg, obs)
    stored = alg.storage["obs"][0]  # [N, obs_dim]: [proprio | goal | image]
    torch.testing.assert_close(alg.policy.split(stored)[1], obs["image"], rtol=0, atol=0)
    before = [p.detach().clone() for p in alg.policy.encoder.parameters()]
    alg.train_mode()
    stats = alg.update()
    assert all(torch.isfinite(v).all() for v in stats.values())
    assert not any(k.startswith("wm/") for k in stats)  # no world model to step
    assert any(not torch.equal(a, b) for a, b in zip(before, alg.policy.encoder.parameters()))
    # the algorithm state (policy with its encoder, optimiser, feature-source bookkeeping) round-trips
    _, alg2 = _make("cnn", "dagger+rl", seed=3)
    alg2.load_state_dict(alg.state_dict())
    torch.testing.assert_close(_params(alg2), _params(alg), rtol=0, atol=0)
    torch.testing.assert_close(alg2.wm.prev_action, alg.wm.prev_action, rtol=0, atol=0)


def test_a_direct_algorithm_needs_an_encoder_policy_and_a_known_signal():
    pol = StudentPolicy(StudentPolicyConfig(**{**TINY_POLICY, "latent_dim": 8, "pred_dim": 0}))
    cfg = StudentDistillationConfig(ppo=PPOConfig(horizon=2, minibatch_size=4))
    with pytest.raises(ValueError, match="image encoder"):
        StudentDistillation(pol, None, TeacherEnsemble([linear_teacher(1.0)]), cfg, 2)
    with pytest.raises(ValueError, match="signal"):
        StudentDistillationConfig(signal="bc")
