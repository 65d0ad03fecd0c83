# SPDX-License-Identifier: MIT
"""HoiEnv does not hide a non-finite reward: only the worlds the NaN guard repaired in a step get reward
0 (and say so in ``info["nan_repaired"]``); a NaN anywhere else reaches the caller."""

from __future__ import annotations

import torch

import dreamwarp.env.hoi_env as hoi_env
from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig


def test_only_repaired_worlds_are_rewarded_zero(monkeypatch):
    reward = hoi_env.compute_reward

    def nan_reward(*args, **kw):  # a NaN term in every world, as absurd clip data gives
        total, terms = reward(*args, **kw)
        return total * float("nan"), {**terms, "p": terms["p"] * float("nan")}

    monkeypatch.setattr(hoi_env, "compute_reward", nan_reward)
    env = HoiEnv(HoiEnvConfig(num_envs=2, object_name="box", groups=("teacher",)), [c for c in load_clips(None).clips if c.object_name == "box"])
    guard = env.sim.nan_guard
    check = guard.check

    def world_0_diverged(joint_q, joint_qd):  # the guard repairs world 0 in this step
        check(joint_q, joint_qd)
        guard.last_bad.copy_(torch.tensor([True, False]))
        return guard.last_bad

    env.reset()
    monkeypatch.setattr(guard, "check", world_0_diverged)
    _, r, _, _, info = env.step(torch.zeros(2, 153))
    assert info["nan_repaired"].tolist() == [True, False]
    assert r[0] == 0 and torch.isnan(r[1])
    assert info["reward_terms"]["p"][0] == 0 and torch.isnan(info["reward_terms"]["p"][1])
    assert torch.isfinite(info["reward_terms"]["b"]).all()  # the other terms are untouched
    assert torch.isnan(info["episode_return"][1]) and info["episode_return"][0] == 0
