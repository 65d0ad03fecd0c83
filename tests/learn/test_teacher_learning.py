# SPDX-License-Identifier: MIT
"""PPO on HoiEnv learns on the CPU (tiny preset, embedded box clips, 20k env-steps; ~7 min on 2 idle cores).

Not in the default run (marker ``learning``): ``python -m pytest -m learning``.

Measured (deterministic rollouts of 90 steps x 16 envs from the same start states; reward per
step / mean episode length / mean episode return), trained vs zero actions vs untrained network:

* seed 0, this project's 2-core VM: 0.177 / 30.0 / 5.32 vs 0.076 / 30.0 / 2.29 vs 0.076 / 30.0 / 2.28
* seed 1, same VM: 0.169 / 29.4 / 4.96 vs 0.076 / 30.0 / 2.29 vs 0.076 / 30.0 / 2.27
* seed 0, a fresh 2-core machine (other float rounding, so another trajectory):
  0.237 / 22.5 / - vs 0.076 / 30.0 / -

Every zero-action episode ends by the key-body termination (the reference walks more than 0.5 m
away from the standing humanoid). The gains over zero actions were 2.2x-3.1x in reward per step and
2.2x-2.3x in return; the trained episodes were 0.75x-1.0x as long (the fresh machine's were
shorter, which an earlier ">= 0.97x" check turned into a failure). The test asserts what held
every time, with a margin: reward per step and return above 1.6x both baselines, and episodes
at least half as long.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.eval.policy_adapter import rollout_returns
from dreamwarp.learn.runners.teacher import (
    TeacherRunConfig,
    make_env,
    make_policy,
    train_teacher,
)


@pytest.mark.slow
@pytest.mark.learning  # not in the default run: python -m pytest -m learning
@pytest.mark.timeout(5400)  # ~7 min on 2 idle cores; 75 min (seed 1) on the 2-core VM shared with 3 other jobs
def test_tiny_teacher_beats_untrained_and_zero_actions(tmp_path):
    cfg = TeacherRunConfig.from_preset("tiny", object_name="box")  # 32 envs, 20 iterations of 32 steps
    runner = train_teacher(cfg, tmp_path / "run")
    trained = runner.alg.policy.eval()
    env = make_env(dataclasses.replace(cfg, num_envs=16))
    after = rollout_returns(env, trained, 90)
    zero = rollout_returns(env, None, 90)
    torch.manual_seed(cfg.seed)
    before = rollout_returns(env, make_policy(cfg), 90)
    for base in (zero, before):  # untrained network ~ zero actions (output layer x0.01 at init)
        assert after["reward_per_step"] > 1.6 * base["reward_per_step"], (after, base)
        assert after["episode_return"] > 1.6 * base["episode_return"], (after, base)
        assert after["episode_length"] >= 0.5 * base["episode_length"], (after, base)
