# SPDX-License-Identifier: MIT
"""PPO on HoiEnv learns on the CPU (tiny preset, embedded box clips, 20k env-steps, a few minutes).

Measured (BENCHMARKS.md, "Teacher learning on the CPU"; the three rollouts start from the same
states): deterministic reward per step 0.177 trained vs 0.076 for zero actions and 0.076 for the
untrained network (which starts at actions ~ 0), mean episode return 5.32 vs 2.29 vs 2.28, mean
episode length 30.0 for all three. Every zero-action episode ends by the key-body termination (the
reference walks more than 0.5 m away from the standing humanoid), so a clearly longer episode needs
a policy that walks: more samples than a CPU test affords. The test asserts the reward and return
gains and that the episodes do not get shorter.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.learn.teacher import TeacherRunConfig, make_env, make_policy, rollout_returns, train_teacher


@pytest.mark.slow
@pytest.mark.learning  # not in the default run: python -m pytest -m learning
@pytest.mark.timeout(3600)  # ~7 min on 2 idle cores, 25+ min on a busy machine
def test_tiny_teacher_beats_untrained_and_zero_actions(tmp_path):
    cfg = TeacherRunConfig.from_preset("tiny", object_name="box")  # 32 envs, 20 iterations of 32 steps
    runner = train_teacher(cfg, tmp_path / "run")
    trained = runner.alg.policy.eval()
    env = make_env(dataclasses.replace(cfg, num_envs=16))
    after = rollout_returns(env, trained, 90)
    zero = rollout_returns(env, None, 90)
    torch.manual_seed(cfg.seed)
    before = rollout_returns(env, make_policy(cfg), 90)
    assert after["reward_per_step"] > 1.6 * zero["reward_per_step"], (after, zero)
    assert after["reward_per_step"] > 1.6 * before["reward_per_step"], (after, before)
    assert after["episode_return"] > 1.6 * zero["episode_return"], (after, zero)
    assert after["episode_return"] > 1.6 * before["episode_return"], (after, before)
    assert after["episode_length"] >= 0.97 * zero["episode_length"], (after, zero)
    assert after["episode_length"] >= 0.97 * before["episode_length"], (after, before)
