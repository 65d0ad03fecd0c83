# SPDX-License-Identifier: MIT
"""PPO on HoiEnv learns on the CPU (tiny preset, embedded box clips, ~20k env-steps, a few minutes).

Measured (BENCHMARKS.md, "Teacher learning on the CPU"): reward per step of deterministic rollouts
0.106 trained vs 0.077 for zero actions vs 0.037 for the untrained network. Episode length rises
above the untrained policy's but not yet above standing still (zero actions): that needs more
samples than a CPU test affords, so it is not asserted here.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.learn.teacher import TeacherRunConfig, make_env, make_policy, rollout_returns, train_teacher


@pytest.mark.slow
def test_tiny_teacher_beats_untrained_and_zero_actions(tmp_path):
    cfg = TeacherRunConfig.from_preset("tiny", object_name="box")  # 32 envs, 20 iterations of 32 steps
    runner = train_teacher(cfg, tmp_path / "run")
    trained = runner.alg.policy.eval()
    env = make_env(dataclasses.replace(cfg, num_envs=16))
    torch.manual_seed(0)
    after = rollout_returns(env, trained, 90)
    zero = rollout_returns(env, None, 90)
    torch.manual_seed(cfg.seed)
    before = rollout_returns(env, make_policy(cfg), 90)
    assert after["reward_per_step"] > 1.15 * zero["reward_per_step"], (after, zero)
    assert after["reward_per_step"] > 2.0 * before["reward_per_step"], (after, before)
    assert after["episode_length"] > 1.3 * before["episode_length"], (after, before)
