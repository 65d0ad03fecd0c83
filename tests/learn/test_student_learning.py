# SPDX-License-Identifier: MIT
"""The student learns on the CPU through the real HoiEnv (tiny preset, embedded box clips, the shared tiny teacher).

After ``train-student --preset tiny`` (4 envs x 16 steps x 16 iterations = 1,024 env-steps: imitation throughout,
two world-model updates per iteration from the third on, c_RL > 0 in the last 7 updates), compared with the untrained
student (the run's initial weights and world model, its normaliser primed on a first observation as a run's is):

* action-matching error on held-out states (another env seed: the teacher drives 4 envs for 48 steps, both students
  filter the same observations): sum over the 153 actions of (mu_S - mu_T)^2, averaged over the states;
* deterministic mean episode return (``policy_returns``: 4 envs x 48 steps, the same starts for both).

Measured for seeds 0, 1, 2 (``DREAMWARP_STUDENT_SEED``; the 2-core VM under load, one torch thread, 154-482 s each):

======  =====================================  =============================  ====================
seed    held-out action error trained / untr.  episode return trained / untr.  episode length
======  =====================================  =============================  ====================
0       0.254 / 7.51 (0.034x)                  1.108 / 0.168 (6.6x)           16.0 / 7.4
1       0.135 / 10.29 (0.013x)                 0.594 / 0.079 (7.5x)           10.1 / 7.4
2       0.286 / 6.88 (0.042x)                  0.528 / 0.106 (5.0x)           10.7 / 6.6
======  =====================================  =============================  ====================

Every run ended with c_RL = 0.1, 28 world-model updates and PCG's teacher share rho at 0.30-0.33 (the floor: the
one-iteration tiny teacher holds still, so the student's reward caught up with it early). The test asserts the error
below 0.5x the untrained student's (measured <= 0.042x) and the return above 2x (measured >= 5.0x).
"""

from __future__ import annotations

import dataclasses
import os

import pytest
import torch

from dreamwarp.eval.policy_adapter import StudentAdapter, TeacherAdapter, policy_returns
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.on_policy import seed_everything
from dreamwarp.learn.runners.student import (
    TRAIN_GROUPS,
    StudentRunConfig,
    make_env,
    train_student,
)
from dreamwarp.learn.runners.teacher import load_teacher
from dreamwarp.models.student_policy import StudentPolicy
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # as measured (and tiny networks are faster on one)

HELD_OUT_SEED = 1000  # env seed of the held-out states (training uses seed 0)
STEPS = 48


@torch.no_grad()
def held_out_action_error(env, teacher, students: list[StudentAdapter], steps: int = STEPS) -> list[float]:
    """Mean sum_A (mu_S - mu_T)^2 of each student on the states the teacher's deterministic actions visit."""
    env.generator.manual_seed(HELD_OUT_SEED)
    obs = env.reset()
    drive = TeacherAdapter(teacher)
    for s in students:
        s.reset(env.num_envs, env.num_actions, env.device)
    err = [torch.zeros(()) for _ in students]
    for _ in range(steps):
        mu_t = drive.act(obs)
        for k, s in enumerate(students):
            err[k] += ((s.act(obs) - mu_t) ** 2).sum(-1).mean()
            s.executed(mu_t)  # the env executes the teacher's action: the filters get it as a_{t-1}
        obs, _, term, trunc, _ = env.step(mu_t)
        for s in students:
            s.episode_start(term | trunc)
    return [float(e) / steps for e in err]


def run_seed(teacher_ckpt, out, seed: int) -> dict[str, float]:
    cfg = StudentRunConfig.from_preset("tiny", teachers=[str(teacher_ckpt)], seed=seed)
    runner = train_student(cfg, out)
    cfg = runner.run_config
    trained = StudentAdapter(runner.alg.policy.eval(), runner.alg.wm.model.eval())
    seed_everything(cfg.seed)  # train_student's order: world model, then policy -> the run's initial weights
    wm0 = WorldModel(cfg.wm_config).eval()
    untrained = StudentAdapter(StudentPolicy(cfg.policy).eval(), wm0)
    teacher, _ = load_teacher(teacher_ckpt)
    # held-out env: another seed, every episode may write the PSI buffer (no roles here)
    env_cfg = dataclasses.replace(cfg, seed=cfg.seed + HELD_OUT_SEED, init=dataclasses.replace(cfg.init, student_only=False))
    env = make_env(env_cfg, groups=TRAIN_GROUPS)
    # the untrained student's normaliser takes its first statistics from a first observation, as a run's does
    obs = env.reset()
    untrained.reset(env.num_envs, env.num_actions, env.device)
    untrained.act(obs)
    untrained.policy.update_normalizers(untrained.policy.pack(obs["proprio"], obs["goal"], untrained.phi))
    torch.manual_seed(0)
    err_trained, err_untrained = held_out_action_error(env, teacher, [trained, untrained])
    torch.manual_seed(0)
    ret_trained = policy_returns(env, trained, STEPS)
    torch.manual_seed(0)
    ret_untrained = policy_returns(env, untrained, STEPS)
    h = runner.history
    return {"err_trained": err_trained, "err_untrained": err_untrained, "err_ratio": err_trained / err_untrained,
            "ret_trained": ret_trained["episode_return"], "ret_untrained": ret_untrained["episode_return"],
            "len_trained": ret_trained["episode_length"], "len_untrained": ret_untrained["episode_length"],
            "c_rl_last": h[-1]["loss/c_rl"], "wm_updates": h[-1]["loss/wm/updates"], "rho_last": h[-1]["loss/pcg/rho"],
            "checkpoint": str(latest_checkpoint(out))}


@pytest.mark.slow
@pytest.mark.learning  # not in the default run: python -m pytest -m learning
@pytest.mark.timeout(5400)
def test_tiny_student_matches_its_teacher_and_beats_the_untrained_student(tiny_teacher_run, tmp_path):
    """Seed 0 by default; thresholds from seeds 0-2 with a margin (module docstring)."""
    seed = int(os.environ.get("DREAMWARP_STUDENT_SEED", "0"))
    r = run_seed(latest_checkpoint(tiny_teacher_run), tmp_path / "run", seed)
    print(r)
    assert r["wm_updates"] > 0 and r["c_rl_last"] > 0  # every phase ran
    assert r["err_trained"] < 0.5 * r["err_untrained"], r
    assert r["ret_trained"] > 2.0 * r["ret_untrained"], r
