# SPDX-License-Identifier: MIT
"""No privileged tensor reaches the student's actor, in the real HoiEnv loop, at training and at evaluation.

One env, two twin observation streams. The env's ``_observe`` runs twice per call: once on the simulated state
(the observation the env returns) and once with the simulator's object state (position, rotation, velocities), the
interaction graph and the object-contact flag replaced by random values; the twin also gets noise on its whole
``teacher`` and ``privileged`` groups. These are exactly the tensors the student's actor must not read: the world
model sees the privileged group only as training targets, never as filter input. The proprio, goal and image groups
of the two streams must be identical (else the perturbation itself would be wrong), the teacher and privileged groups
must differ (else the test could not fail).

Training: learner A gets the env's observations, its twin B the perturbed ones, through ``OnPolicyRunner`` on the
student run's env (all envs student-driven, so A's actions drive the env and are also B's executed actions). At every
step the student's mean, value and executed action of A and B must be equal while their teacher means differ; after
each update B takes A's whole state (the teacher's supervision legitimately differs between the two, and with it the
weights). The run spans the imitation phase, world-model updates and c_RL > 0. Evaluation: two student adapters (the
trained weights) on the same two streams of an evaluation rollout give identical actions, and the evaluation env
builds no teacher or privileged group at all.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import pytest
import torch

from dreamwarp.eval.policy_adapter import StudentAdapter
from dreamwarp.learn.algorithms.distillation import TeacherEnsemble
from dreamwarp.learn.algorithms.pcg import PCGConfig
from dreamwarp.learn.algorithms.rl_schedule import RLCoefSchedule
from dreamwarp.learn.algorithms.student_distillation import StudentDistillation
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.on_policy import (
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.learn.runners.student import (
    EVAL_GROUPS,
    TRAIN_GROUPS,
    StudentRunConfig,
    make_env,
    make_train_env,
    resolve_config,
)
from dreamwarp.learn.runners.teacher import load_teacher
from dreamwarp.models.student_policy import StudentPolicy
from dreamwarp.models.world_model import WorldModel
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.state_types import BodyState

pytestmark = pytest.mark.usefixtures("one_torch_thread")

HIDDEN = ("obj_pos", "obj_quat", "obj_lin_vel", "obj_ang_vel", "obj_contact", "ig")  # only teacher / privileged read them
SAME = ("proprio", "goal", "image")
DIFFERENT = ("teacher", "privileged")


class TwinEnv:
    """Steps a HoiEnv and keeps, in ``twin`` / ``twin_final``, the observation it would have given with random object
    state, IG and object contact, plus noise on the teacher and privileged groups (see the module docstring)."""

    def __init__(self, env, seed: int = 7) -> None:
        self.env, self.num_envs, self.device, self.num_actions = env, env.num_envs, env.device, env.num_actions
        self.g = torch.Generator().manual_seed(seed)
        self._seen: list[dict[str, torch.Tensor]] = []
        original = env._observe
        # the twin follows the unfused step (a whole observation before the reset, one after it for the reset envs);
        # the fused step gives the same observations (tests/env/test_hoi_env_fused_observation.py)
        env.fuse_observation = False

        def observe(sim: BodyState, *args, **kwargs) -> dict[str, torch.Tensor]:
            self._seen.append(original(self._scramble(sim), *args, **kwargs))
            return original(sim, *args, **kwargs)

        env._observe = observe
        self.twin: dict[str, torch.Tensor] = {}
        self.twin_final: dict[str, torch.Tensor] = {}

    def _scramble(self, sim: BodyState) -> BodyState:
        rnd = {k: 2.0 * torch.randn(getattr(sim, k).shape, generator=self.g) for k in HIDDEN}
        rnd["obj_quat"] = torch.nn.functional.normalize(rnd["obj_quat"], dim=-1)
        rnd["obj_contact"] = (rnd["obj_contact"] > 0).float()
        return dataclasses.replace(sim, **rnd)

    def _noisy(self, obs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {k: v + torch.randn(v.shape, generator=self.g) if k in DIFFERENT else v for k, v in obs.items()}

    def _check(self, clean: Mapping[str, torch.Tensor], twin: Mapping[str, torch.Tensor]) -> None:
        for k in SAME:
            assert torch.equal(clean[k], twin[k]), k
        for k in DIFFERENT:
            if k in clean:
                assert not torch.allclose(clean[k], twin[k]), k

    def reset(self) -> dict[str, torch.Tensor]:
        self._seen.clear()
        obs = self.env.reset()
        self.twin = self._noisy(self._seen.pop())
        self._check(obs, self.twin)
        return obs

    def step(self, actions: torch.Tensor, *, psi_eligible: torch.Tensor | None = None, auto_reset: bool = True):
        self._seen.clear()
        obs, r, term, trunc, info = self.env.step(actions, psi_eligible=psi_eligible, auto_reset=auto_reset)
        pre, fresh = self._seen if auto_reset else (self._seen[0], self._seen[0])  # pre-reset, then the reset envs'
        done = term | trunc if auto_reset else torch.zeros_like(term)
        twin = {k: torch.where(done.view((-1,) + (1,) * (v.dim() - 1)), fresh[k], v) for k, v in pre.items()}
        self.twin, self.twin_final = self._noisy(twin), self._noisy(pre)
        self._check(obs, self.twin)
        self._check(info["final_obs"], self.twin_final)
        return obs, r, term, trunc, info


class TwinLearner:
    """The runner's algorithm: A acts on the env's observations, B on the twin's; each step's student outputs compared."""

    def __init__(self, a: StudentDistillation, b: StudentDistillation, env: TwinEnv) -> None:
        self.a, self.b, self.env = a, b, env
        self.steps = 0
        self.b.load_state_dict(self.a.state_dict())

    iteration = property(lambda self: self.a.iteration)
    horizon = property(lambda self: self.a.horizon)
    psi_eligible = property(lambda self: self.a.psi_eligible)

    def _both(self, fa, fb):
        rng = torch.get_rng_state()
        out_a = fa()
        torch.set_rng_state(rng)
        out_b = fb()
        return out_a, out_b

    def act(self, obs):
        act_a, act_b = self._both(lambda: self.a.act(obs), lambda: self.b.act(self.env.twin))
        pa, pb = self.a._pending, self.b._pending
        for k in ("mu", "values", "obs", "deter", "stoch"):
            assert torch.equal(pa[k], pb[k]), (k, self.a.iteration, self.steps)
        assert torch.equal(act_a, act_b)
        assert not torch.allclose(pa["teacher_mu"], pb["teacher_mu"])  # the teacher did see the perturbation
        self.steps += 1
        return act_a

    def process_env_step(self, obs, r, term, trunc, info) -> None:
        self._both(lambda: self.a.process_env_step(obs, r, term, trunc, info),
                   lambda: self.b.process_env_step(self.env.twin, r, term, trunc, {"final_obs": self.env.twin_final}))
        k = self.a.storage.step - 1
        assert torch.equal(self.a.storage["rewards"][k], self.b.storage["rewards"][k])  # truncation bootstraps too

    def compute_returns(self, obs) -> None:
        self._both(lambda: self.a.compute_returns(obs), lambda: self.b.compute_returns(self.env.twin))
        assert torch.equal(self.a.storage["returns"], self.b.storage["returns"])

    def update(self) -> dict[str, torch.Tensor]:
        out = self.a.update()
        self.b.storage.clear()
        self.b.load_state_dict(self.a.state_dict())  # the supervision differed; the weights are re-synced
        return out

    def train_mode(self) -> None:
        self.a.train_mode()
        self.b.train_mode()

    def eval_mode(self) -> None:
        self.a.eval_mode()
        self.b.eval_mode()

    def seed(self, seed: int) -> None:
        self.a.seed(seed)
        self.b.seed(seed)

    def state_dict(self):
        return self.a.state_dict()


def _config(teacher: str) -> StudentRunConfig:
    cfg = StudentRunConfig.from_preset("tiny", teachers=[teacher], num_envs=2, episode_length=12)
    a = cfg.algorithm
    alg = dataclasses.replace(a, ppo=dataclasses.replace(a.ppo, horizon=6, minibatch_size=12, mini_epochs=1),
                              rl=RLCoefSchedule(warmup=1, ramp=1), pcg=PCGConfig(mode="fixed", rho_init=0.0),
                              wm=dataclasses.replace(a.wm, warmup_env_steps=12))
    return dataclasses.replace(cfg, algorithm=alg)


@pytest.mark.slow
def test_no_privileged_tensor_reaches_the_students_actor(tiny_teacher_run):
    ckpt = str(latest_checkpoint(tiny_teacher_run))
    teacher, tcfg = load_teacher(ckpt)
    cfg = resolve_config(_config(ckpt), [tcfg])

    def learner() -> StudentDistillation:
        seed_everything(0)
        return StudentDistillation(StudentPolicy(cfg.policy), WorldModel(cfg.wm_config), TeacherEnsemble([teacher]),
                                   cfg.algorithm, cfg.num_envs)

    env = TwinEnv(make_train_env(cfg, [tcfg]))
    twin = TwinLearner(learner(), learner(), env)
    hist = OnPolicyRunner(env, twin, RunnerConfig(progress_bar=False, tensorboard=False)).learn(4)
    assert twin.steps == 4 * 6
    assert hist[-1]["loss/wm/updates"] > 0 and hist[-1]["loss/c_rl"] > 0  # the checks spanned every phase

    # evaluation: the adapters of the trained student on the two streams, no auto-reset, from each clip's start
    policy, model = twin.a.policy.eval(), twin.a.wm.model.eval()
    eval_cfg = dataclasses.replace(cfg, init=ReferenceInitConfig(mode="start", psi=1))
    eval_env = TwinEnv(make_env(eval_cfg, num_envs=2, groups=TRAIN_GROUPS))
    sa, sb = StudentAdapter(policy, model), StudentAdapter(policy, model)
    obs = eval_env.env.set_clips(torch.tensor([0, 1]))  # evaluate_policy's start: frame 0 of each clip
    twin_obs = eval_env._noisy(eval_env._seen[-1])
    eval_env._check(obs, twin_obs)
    for s in (sa, sb):
        s.reset(2, eval_env.num_actions, "cpu")
    for _ in range(8):
        rng = torch.get_rng_state()
        a = sa.act(obs)
        torch.set_rng_state(rng)
        b = sb.act(twin_obs)
        assert torch.equal(a, b) and torch.equal(sa.phi, sb.phi)
        obs, *_ = eval_env.step(a, auto_reset=False)
        twin_obs = eval_env.twin
    assert make_env(eval_cfg, num_envs=1).cfg.groups == EVAL_GROUPS  # what `dreamwarp eval` builds for a student
