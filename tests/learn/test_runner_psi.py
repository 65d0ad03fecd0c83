# SPDX-License-Identifier: MIT
"""The runner hands an algorithm's ``psi_eligible`` mask to ``env.step`` (docs/student.md#reference-buffer-curriculum): the roles of the running
episodes, read after ``act``; envs whose ``step`` takes no such keyword, and algorithms without the mask, are stepped
as before."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the fake envs live beside the tests (import-mode=importlib)
from student_fake_env import StudentFakeEnv, linear_teacher

from dreamwarp.learn.algorithms.distillation import TeacherEnsemble
from dreamwarp.learn.algorithms.pcg import PCGConfig
from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig
from dreamwarp.learn.algorithms.student_distillation import (
    StudentDistillation,
    StudentDistillationConfig,
)
from dreamwarp.learn.runners.on_policy import OnPolicyRunner, RunnerConfig
from dreamwarp.learn.world_model.online import OnlineWMConfig
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig
from dreamwarp.models.student_policy import StudentPolicy, StudentPolicyConfig
from dreamwarp.models.wm_config import preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")

N, H = 16, 6
TINY = {"proprio_dim": 8, "goal_horizons": 2, "goal_per_horizon": 2, "goal_object_start": 0, "goal_object_dim": 2,
        "prop_hidden": (16,), "token_dim": 8, "heads": 2, "ff_dim": 16, "actor_hidden": (16,), "critic_hidden": (16,)}


class RecordingEnv(StudentFakeEnv):
    """The fake student env with HoiEnv's keyword; remembers every mask it was given."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.masks: list[torch.Tensor | None] = []

    def step(self, actions: torch.Tensor, *, psi_eligible: torch.Tensor | None = None):
        self.masks.append(None if psi_eligible is None else psi_eligible.clone())
        return super().step(actions)


class RoleSpy(StudentDistillation):
    """Remembers the student-driven envs of each act() (the episodes the env step then ends)."""

    def act(self, obs):
        out = super().act(obs)
        self.roles.append(self.pcg.student_driven.clone())
        return out


def _student(env_cls: type) -> tuple[StudentFakeEnv, RoleSpy]:
    wm_cfg = preset("tiny")
    cfg = StudentDistillationConfig(ppo=PPOConfig(horizon=H, minibatch_size=2 * N, mini_epochs=1),
                                    pcg=PCGConfig(mode="fixed", rho_init=0.5), wm=OnlineWMConfig(train=False))
    alg = RoleSpy(StudentPolicy(StudentPolicyConfig.for_world_model(wm_cfg, **TINY)), WorldModel(wm_cfg),
                  TeacherEnsemble([linear_teacher()]), cfg, N)
    alg.roles = []
    return env_cls(N, episode_length=4), alg


def test_runner_passes_the_students_roles_as_the_psi_mask():
    env, alg = _student(RecordingEnv)
    OnPolicyRunner(env, alg, RunnerConfig(progress_bar=False, tensorboard=False)).learn(2)
    assert len(env.masks) == 2 * H == len(alg.roles)
    for mask, roles in zip(env.masks, alg.roles):
        assert mask is not None and torch.equal(mask, roles)
    changed = [not torch.equal(a, b) for a, b in zip(alg.roles, alg.roles[1:])]
    assert any(changed) and 0 < int(alg.roles[0].sum()) < N  # mixed roles, redrawn at episode ends: the check can fail


def test_envs_without_the_keyword_and_algorithms_without_the_mask_step_as_before():
    env, alg = _student(StudentFakeEnv)  # step(actions) only
    OnPolicyRunner(env, alg, RunnerConfig(progress_bar=False, tensorboard=False)).learn(1)
    rec = RecordingEnv(N, episode_length=4)  # takes the keyword, but PPO has no psi_eligible
    ppo = PPO(ActorCritic(8, 4, ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,))),
              PPOConfig(horizon=H, minibatch_size=2 * N, mini_epochs=1), N)
    OnPolicyRunner(rec, ppo, RunnerConfig(progress_bar=False, tensorboard=False)).learn(1)
    assert rec.masks == [None] * H
