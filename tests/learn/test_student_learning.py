# SPDX-License-Identifier: MIT
"""The student learns on the CPU through the real HoiEnv (tiny sizes, embedded box clips) from a teacher that moves:
the learning tier's trained teacher (tests/learn/learned_teacher.py, 20 PPO iterations, shared with
test_teacher_learning.py; its actions are far from zero: sum_A mu_T^2 = 3.04 on the held-out states, against
~0.002 for the one-iteration tiny teacher that the other tests use).

After :func:`student_config`'s run (4 envs x 16 steps x 16 iterations = 1,024 env-steps: imitation throughout, two
world-model updates per iteration from the third on, c_RL > 0 in the last 7 updates), compared on held-out states
(another env seed) with two policies that need no learning: zero actions, and the teacher's mean action there (a
constant [153], the best constant action in squared error):

* action-matching error: the teacher drives 4 envs for 48 steps; sum over the 153 actions of (mu - mu_T)^2, averaged
  over the states (the constants' errors are computed from the recorded mu_T);
* deterministic mean episode return (``policy_returns``: 4 envs x 48 steps, the same starts for every policy).

Measured for seeds 0, 1, 2 (``DREAMWARP_STUDENT_SEED``; the teacher of seed 0; the 2-core VM under load ~3, one
torch thread, 44-45 s each):

======  ==========================================  =============================  ===================
seed    action error trained / zero / mean action   episode return trained / zero   / mean action
======  ==========================================  =============================  ===================
0       0.490 / 3.039 / 1.646 (0.30x mean)           1.88 / 0.99 (1.89x)             0.74 (2.52x)
1       0.722 / 3.039 / 1.646 (0.44x)                1.29 / 0.99 (1.30x)             0.74 (1.74x)
2       0.309 / 3.039 / 1.646 (0.19x)                1.40 / 0.99 (1.41x)             0.74 (1.88x)
======  ==========================================  =============================  ===================

(Reward per step: 0.137 / 0.121 / 0.124 against 0.083 for zero actions and 0.054 for the mean action; the teacher
itself scores 0.118 per step there and an episode return of 1.42: 1.43x zero actions', 1.91x the mean action's.)
With the 10-iteration teacher this test used before, the teacher's return was 0.89x its mean action's (1.13x per
step) and the students' 0.91x-1.35x over these seeds: no margin to assert, hence the 20 iterations. With the tiny
preset's 4 mini-epochs instead of 16 (seed 0, that teacher) the error was 0.97x the mean action's and the return
below zero actions': the check that failed it. The test asserts the error below ``ERR_FRACTION`` = 0.6x both
constants' (measured <= 0.44x), the return above ``RET_OVER_ZERO`` = 1.1x zero actions' (measured >= 1.30x) and
above ``RET_OVER_MEAN`` = 1.3x the mean action's (measured >= 1.74x). A learner that does not learn (learning rate
0, seed 0) fails it: error 10.9, return 0.17.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.eval.policy_adapter import StudentAdapter, TeacherAdapter, policy_returns
from dreamwarp.learn.algorithms.pcg import PCGConfig
from dreamwarp.learn.algorithms.ppo import PPOConfig
from dreamwarp.learn.algorithms.rl_schedule import RLCoefSchedule
from dreamwarp.learn.algorithms.student_distillation import StudentDistillationConfig
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.student import (
    TRAIN_GROUPS,
    StudentRunConfig,
    make_env,
    train_student,
)
from dreamwarp.learn.runners.teacher import load_teacher
from dreamwarp.learn.world_model.online import OnlineWMConfig
from dreamwarp.models.image_encoders import ImageEncoderConfig
from dreamwarp.models.latent_distillation import LatentDistillConfig
from dreamwarp.models.student_policy import StudentPolicyConfig
from dreamwarp.tasks.reference_init import ReferenceInitConfig

sys.path.insert(0, str(Path(__file__).parent))  # the learning tier's shared teacher (import-mode=importlib)
from learned_teacher import learned_teacher_run  # noqa: E402, F401 - the session fixture

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # as measured (and tiny networks are faster on one)

HELD_OUT_SEED = 1000  # env seed of the held-out states (training uses seed 0)
STEPS = 48
TEACHER_MOVES = 1.0  # sum_A mu_T^2 on the held-out states above this (measured 3.04; the one-iteration teacher ~0.002)
ERR_FRACTION = 0.6  # the student's action error below this x zero actions' and the mean action's (measured <= 0.44x)
RET_OVER_ZERO = 1.1  # the student's episode return above this x zero actions' (measured 1.30x-1.89x)
RET_OVER_MEAN = 1.3  # ... and above this x the constant mean action's (measured 1.74x-2.52x)


def student_config(teacher: str, seed: int = 0) -> StudentRunConfig:
    """The run the test trains, every setting it depends on written out (not read from the ``tiny`` preset, which
    may move): its sizes (4 envs x 16 steps x 16 iterations, minibatches of 32, lr 1e-3, the small networks), c_RL 0
    up to iteration 8 then a 3-iteration ramp to 0.1, world-model updates (2 per iteration) after 128 env-steps,
    PCG rho 0.8 in [0.3, 0.8], hybrid reference init with probability 0.1, PSI of 3 slots updated by student-driven
    envs only; 16 mini-epochs instead of the preset's 4 (the simulation is the cost, gradient steps are cheap: with 4
    the student's held-out action error was 0.97x the constant mean action's, with 16 0.21x, both from the earlier
    10-iteration teacher; module docstring)."""
    return StudentRunConfig(
        preset="tiny", teachers=[teacher], seed=seed, num_envs=4, iterations=16, save_interval=16, episode_length=100,
        wm_preset="tiny", wm_mode="online", features="wm",
        init=ReferenceInitConfig(mode="hybrid", hybrid_init_prob=0.1, psi=3, student_only=True),
        policy=StudentPolicyConfig(prop_hidden=(64,), token_dim=32, layers=1, heads=2, ff_dim=64, dropout=0.1,
                                   actor_hidden=(64,), critic_hidden=(64,)),
        # a direct student's encoder (tests/learn/compare_baselines.py): the preset's small ResNet stem and ViT
        encoder=ImageEncoderConfig(resnet_stem="imagenet", vit_dim=32, vit_layers=1, vit_heads=2, vit_mlp=64),
        algorithm=StudentDistillationConfig(
            ppo=PPOConfig.student(horizon=16, minibatch_size=32, mini_epochs=16, learning_rate=1e-3),
            pcg=PCGConfig(mode="pcg", rho_max=0.8, rho_min=0.3, rho_init=0.8),
            rl=RLCoefSchedule(warmup=8, ramp=3, final=0.1),
            latent=LatentDistillConfig(coef=0.1, horizon=3),
            wm=OnlineWMConfig(updates_per_iteration=2, warmup_env_steps=128)))


class ConstantAdapter:
    """One action [A] in every env at every step: zeros (the zero-action policy) or the teacher's mean action."""

    def __init__(self, action: torch.Tensor) -> None:
        self.action = action
        self._batch: torch.Tensor | None = None

    def reset(self, num_envs: int, num_actions: int, device: str | torch.device) -> None:
        self._batch = self.action.to(device).expand(num_envs, num_actions).clone()

    def act(self, obs) -> torch.Tensor:
        if self._batch is None:
            raise RuntimeError("ConstantAdapter: call reset() before act()")
        return self._batch

    def episode_start(self, mask: torch.Tensor) -> None:
        pass

    def executed(self, actions: torch.Tensor) -> None:
        pass


@torch.no_grad()
def held_out_action_error(env, teacher, students: list[StudentAdapter],
                          steps: int = STEPS) -> tuple[list[float], torch.Tensor]:
    """Mean sum_A (mu_S - mu_T)^2 of each student on the states the teacher's deterministic actions visit, and the
    teacher's actions there [steps, N, A]."""
    env.generator.manual_seed(HELD_OUT_SEED)
    obs = env.reset()
    drive = TeacherAdapter(teacher)
    for s in students:
        s.reset(env.num_envs, env.num_actions, env.device)
    err = [torch.zeros(()) for _ in students]
    mus = []
    for _ in range(steps):
        mu_t = drive.act(obs)
        mus.append(mu_t.clone())
        for k, s in enumerate(students):
            err[k] += ((s.act(obs) - mu_t) ** 2).sum(-1).mean()
            s.executed(mu_t)  # the env executes the teacher's action: the filters get it as a_{t-1}
        obs, _, term, trunc, _ = env.step(mu_t)
        for s in students:
            s.episode_start(term | trunc)
    return [float(e) / steps for e in err], torch.stack(mus)


def constant_errors(mu_t: torch.Tensor) -> tuple[float, float, torch.Tensor]:
    """Action errors of the zero action and of the teacher's mean action on the teacher's actions [S, N, A] (the
    mean over those states: the best constant action there), and that mean [A]."""
    flat = mu_t.reshape(-1, mu_t.shape[-1])
    mean = flat.mean(0)
    return float((flat ** 2).sum(-1).mean()), float(((flat - mean) ** 2).sum(-1).mean()), mean


def held_out_env(cfg: StudentRunConfig):
    """The held-out env: another seed, every episode may write the PSI buffer (no roles here)."""
    env_cfg = dataclasses.replace(cfg, seed=cfg.seed + HELD_OUT_SEED, init=dataclasses.replace(cfg.init, student_only=False))
    return make_env(env_cfg, groups=TRAIN_GROUPS)


def run_seed(teacher_ckpt, out, seed: int, cfg: StudentRunConfig | None = None) -> dict[str, float]:
    runner = train_student(cfg or student_config(str(teacher_ckpt), seed), out)
    cfg = runner.run_config
    trained = StudentAdapter(runner.alg.policy.eval(), runner.alg.wm.model.eval())
    teacher, _ = load_teacher(teacher_ckpt)
    env = held_out_env(cfg)
    torch.manual_seed(0)
    (err_trained,), mu_t = held_out_action_error(env, teacher, [trained])
    err_zero, err_mean, mean = constant_errors(mu_t)
    ret = {}
    for name, adapter in (("trained", trained), ("zero", ConstantAdapter(torch.zeros_like(mean))),
                          ("mean", ConstantAdapter(mean))):
        torch.manual_seed(0)
        ret[name] = policy_returns(env, adapter, STEPS)
    h = runner.history
    return {"err_trained": err_trained, "err_zero": err_zero, "err_mean": err_mean,
            **{f"ret_{k}": v["episode_return"] for k, v in ret.items()},
            **{f"len_{k}": v["episode_length"] for k, v in ret.items()},
            **{f"rps_{k}": v["reward_per_step"] for k, v in ret.items()},
            "c_rl_last": h[-1]["loss/c_rl"], "wm_updates": h[-1]["loss/wm/updates"], "rho_last": h[-1]["loss/pcg/rho"],
            "checkpoint": str(latest_checkpoint(out))}


@pytest.mark.slow
@pytest.mark.learning  # not in the default run: python -m pytest -m learning
@pytest.mark.timeout(5400)
def test_tiny_student_beats_zero_and_mean_actions_of_a_moving_teacher(learned_teacher_run, tmp_path):
    """Seed 0 by default; thresholds from seeds 0-2 with a margin (module docstring)."""
    seed = int(os.environ.get("DREAMWARP_STUDENT_SEED", "0"))
    r = run_seed(latest_checkpoint(learned_teacher_run), tmp_path / "run", seed)
    print(r)
    assert r["wm_updates"] > 0 and r["c_rl_last"] > 0  # every phase ran
    assert r["err_zero"] > TEACHER_MOVES, r  # the teacher's actions are far from zero
    for base in ("zero", "mean"):
        assert r["err_trained"] < ERR_FRACTION * r[f"err_{base}"], (base, r)
    assert r["ret_trained"] > RET_OVER_ZERO * r["ret_zero"], r
    assert r["ret_trained"] > RET_OVER_MEAN * r["ret_mean"], r
