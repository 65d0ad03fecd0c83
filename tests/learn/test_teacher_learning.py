# SPDX-License-Identifier: MIT
"""PPO on HoiEnv learns on the CPU: the learning tier's shared teacher (tests/learn/learned_teacher.py: tiny sizes,
embedded box clips, 32 envs x 32 steps x 20 iterations = 20,480 env-steps, every setting written out there), trained
once per session and also the teacher tests/learn/test_student_learning.py distils from.

Not in the default run (marker ``learning``): ``python -m pytest -m learning``.

Measured (deterministic rollouts of 90 steps x 16 envs from the same start states; reward per step / mean episode
length / mean episode return), trained vs zero actions vs untrained network, on the 2-core VM shared with other
jobs (the same numbers on every run; the training took 25 s per iteration under a load of 7-12, 8-11 s under ~3):

* seed 0, 20 iterations: 0.163 / 24.0 / 3.92 vs 0.076 / 30.0 / 2.29 vs 0.076 / 30.0 / 2.28 (2.14x per step, 1.71x
  on return)
* the same run after 8, 10 and 12 iterations: 1.31x, 1.45x and 1.58x per step; with 8 mini-epochs, 10 iterations:
  1.47x. 20, not 10, because after 10 the teacher's held-out return was below its constant mean action's, so the
  student test could not ask its student to beat that (test_student_learning.py)
* earlier measurements of 20 iterations: 2.2x-3.1x over seeds 0 and 1 and two machines

Every zero-action episode ends by the key-body termination (the reference walks more than 0.5 m away from the
standing humanoid) after 30 steps. The test asserts the reward per step and the episode return above
``GAIN`` = 1.25x both baselines (measured >= 1.71x) and episodes at least half as long. A learner that does not
learn fails it: the untrained network scores 1.00x zero actions (a learning rate of 0 leaves the weights there).

Time (2-core VM): training the teacher 156 s (20 iterations, ~7.5 s each under a load of ~3; 10 iterations took
80 s, and 25 s per iteration under a load of 7-12), then ~37 s of rollouts; the whole learning tier with ``-n auto``
4 min 3 s under a load of ~2-3 (the student test trains the teacher on one worker while the Dreamer test runs on the
other, then this test's rollouts and the student's training run side by side; 3 min 24 s with 10 iterations).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.eval.policy_adapter import rollout_returns
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.teacher import load_teacher, make_env, make_policy

sys.path.insert(0, str(Path(__file__).parent))  # the learning tier's shared teacher (import-mode=importlib)
from learned_teacher import ITERATIONS, learned_teacher_config, learned_teacher_run  # noqa: E402, F401

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # as measured

GAIN = 1.25  # measured 2.14x per step, 1.71x on return (seed 0, 20 iterations): see the module docstring


@pytest.mark.slow
@pytest.mark.learning  # not in the default run: python -m pytest -m learning
@pytest.mark.timeout(5400)
def test_tiny_teacher_beats_untrained_and_zero_actions(learned_teacher_run):
    ckpt = latest_checkpoint(learned_teacher_run)
    trained, cfg = load_teacher(ckpt)
    assert ckpt.name == f"model_{ITERATIONS:06d}.pt" and cfg == learned_teacher_config()  # the measured run
    env = make_env(dataclasses.replace(cfg, num_envs=16))
    after = rollout_returns(env, trained, 90)
    zero = rollout_returns(env, None, 90)
    torch.manual_seed(cfg.seed)  # train_teacher's order: the run's initial weights
    before = rollout_returns(env, make_policy(cfg), 90)
    print({"trained": after, "zero": zero, "untrained": before})
    for base in (zero, before):  # untrained network ~ zero actions (output layer x0.01 at init)
        assert after["reward_per_step"] > GAIN * base["reward_per_step"], (after, base)
        assert after["episode_return"] > GAIN * base["episode_return"], (after, base)
        assert after["episode_length"] >= 0.5 * base["episode_length"], (after, base)
