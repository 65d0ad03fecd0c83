# SPDX-License-Identifier: MIT
"""Specialists (box, chair) -> a generalist on HoiEnv: per-object envs, per-env teachers, eval per object."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.env.multi_object_env import MultiObjectEnv
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.generalist import train_generalist
from dreamwarp.learn.runners.teacher import load_teacher, make_env

pytestmark = pytest.mark.slow  # every test needs two trained specialists and their envs

# the generalist's held-out imitation error below this fraction of the zero-output policy's (an untrained network,
# output layer x0.01, scores about the same: 1.02x). Measured (seed 0, 6 iterations): trained 5.9e-4, zero output
# 1.72e-3 (0.35x), untrained 1.75e-3
ZERO_FRACTION = 0.6


@pytest.fixture(scope="module")
def specialists(tiny_teacher_run, tiny_chair_run):
    """The session's tiny box and chair teachers (one iteration each)."""
    return [latest_checkpoint(tiny_teacher_run), latest_checkpoint(tiny_chair_run)]


@pytest.fixture(scope="module")
def specialist_envs(specialists):
    """Two 2-env HoiEnvs with the specialists' configs (each test resets them before use)."""
    return [make_env(load_teacher(p)[1], num_envs=2) for p in specialists]


def test_multi_object_env_concatenates_and_indexes(specialist_envs):
    envs = specialist_envs
    env = MultiObjectEnv(envs)
    obs = env.reset()
    assert obs["teacher"].shape == (4, 3198) and obs["specialist"].tolist() == [0, 0, 1, 1]
    obs, r, term, trunc, info = env.step(torch.zeros(4, 153))
    assert r.shape == (4,) and info["reward_terms"]["ig"].shape == (4,) and info["final_obs"]["specialist"].shape == (4,)
    assert torch.allclose(obs["teacher"][2:], envs[1]._obs["teacher"])  # rows of the chair env
    with pytest.raises(ValueError, match="actions"):
        env.step(torch.zeros(3, 153))


def test_generalist_imitates_each_specialist(specialists, specialist_envs, tmp_path, capsys):
    # held-out states of both objects, labelled by their own specialist
    held = MultiObjectEnv(specialist_envs).reset()
    teachers = [load_teacher(p)[0] for p in specialists]
    target = torch.cat([teachers[i].mu(held["teacher"][held["specialist"] == i]) for i in range(2)]).detach()

    def imitation_error(policy) -> float:
        with torch.no_grad():
            return float(((policy.mu(held["teacher"]) - target) ** 2).sum(-1).mean())

    runner = train_generalist(specialists, tmp_path / "gen", iterations=6, num_envs=2, beta_start=0, beta_decay=1000,
                              learning_rate=1e-3, mini_epochs=8)
    assert runner.history[0]["loss/beta"] == 1.0
    from dreamwarp.learn.runners.teacher import make_policy

    before = imitation_error(make_policy(load_teacher(specialists[0])[1]))  # an untrained network
    after = imitation_error(runner.alg.policy)
    zero = float((target ** 2).sum(-1).mean())  # the zero-output policy's error (the specialists' actions are small)
    assert after < 0.5 * before, (before, after)
    assert after < ZERO_FRACTION * zero, (zero, after)  # a real margin below what zero actions score
    # the generalist's run folder is a teacher run: evaluate it on one of its objects
    ckpt = latest_checkpoint(tmp_path / "gen")
    assert main(["eval", str(ckpt), "--object", "chair", "--out", str(tmp_path / "ev")]) == 0
    assert "| chair | 2 |" in capsys.readouterr().out


def test_specialists_must_differ(specialists, tmp_path):
    with pytest.raises(ValueError, match="different object"):
        train_generalist([specialists[0], specialists[0]], tmp_path / "g", iterations=1)
