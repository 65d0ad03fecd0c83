# SPDX-License-Identifier: MIT
"""Runner + PPO on the point-mass toy env: real learning, TensorBoard/checkpoint output, exact resume."""

import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the toy env lives beside the tests (import-mode=importlib)
from point_mass_env import PointMassEnv  # noqa: E402

from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.on_policy import (
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

NET = ActorCriticConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), activation="elu", init_log_std=-0.7)
PPO_CFG = PPOConfig(horizon=32, minibatch_size=512, mini_epochs=5, learning_rate=1e-3)


def _runner(log_dir=None, seed=0, save_interval=500, num_envs=64):
    seed_everything(seed)  # before the networks are built: their initial weights come from the global RNG
    env = PointMassEnv(num_envs, seed=seed)
    ppo = PPO(ActorCritic(6, 2, NET), PPO_CFG, num_envs)
    cfg = RunnerConfig(seed=seed, save_interval=save_interval, progress_bar=False)
    return OnPolicyRunner(env, ppo, cfg, log_dir=log_dir, run_config={"ppo": PPO_CFG, "net": NET, "runner": cfg})


@pytest.mark.slow
def test_ppo_learns_point_mass_reaching(tmp_path, one_torch_thread):
    runner = _runner(tmp_path / "run", save_interval=20)
    hist = runner.learn(30)  # about 4 s on one CPU thread
    first = sum(h["reward/mean_step"] for h in hist[:4]) / 4
    last = sum(h["reward/mean_step"] for h in hist[-5:]) / 5
    assert last > 2.0 * first and last > 0.6, (first, last)  # measured: 0.27 -> 0.8 (seeds 0-2)
    # episodes that start after the first reset (iterations 2-4) against the end of training
    ret_first = sum(h["episode/return"] for h in hist[2:5]) / 3
    ret_last = sum(h["episode/return"] for h in hist[-5:]) / 5
    assert ret_last > 1.5 * ret_first, (ret_first, ret_last)
    assert hist[-1]["reward_terms/distance"] < hist[0]["reward_terms/distance"]
    run = tmp_path / "run"
    assert (run / "model_000020.pt").is_file() and latest_checkpoint(run) == run / "model_000030.pt"
    assert json.loads((run / "config.json").read_text())["ppo"]["horizon"] == 32
    assert any(p.name.startswith("events.out.tfevents") for p in run.iterdir())
    assert not any(p.suffix == ".tmp" for p in run.iterdir())


@pytest.mark.slow
def test_resume_is_bitwise_identical(tmp_path, one_torch_thread):
    straight = _runner(num_envs=16)
    straight.learn(6)

    first = _runner(tmp_path / "a", num_envs=16, save_interval=3)
    first.learn(3)
    resumed = _runner(num_envs=16)
    assert resumed.resume(tmp_path / "a") == tmp_path / "a" / "model_000003.pt"  # latest in the run folder
    assert resumed.iteration == 3
    resumed.learn(6)

    a, b = straight.alg.state_dict(), resumed.alg.state_dict()
    for k, v in a["policy"].items():
        assert torch.equal(v, b["policy"][k]), k  # weights and normaliser statistics
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert all(torch.equal(sa[i]["exp_avg"], sb[i]["exp_avg"]) for i in sa)
    assert torch.equal(straight.env.pos, resumed.env.pos)
    # and a run with another seed differs (the comparison can fail)
    other = _runner(num_envs=16, seed=1)
    other.learn(1)
    assert not torch.equal(other.alg.policy.actor[0].weight, straight.alg.policy.actor[0].weight)


def test_time_limit_stops_and_saves(tmp_path, one_torch_thread):
    seed_everything(0)
    env = PointMassEnv(16, seed=0)
    ppo = PPO(ActorCritic(6, 2, NET), PPO_CFG, 16)
    cfg = RunnerConfig(seed=0, save_interval=500, progress_bar=False, tensorboard=False, time_limit_s=0.0)
    runner = OnPolicyRunner(env, ppo, cfg, log_dir=tmp_path / "run")
    runner.learn(50)
    assert runner.iteration == 1  # the first iteration passes a zero limit: stop after it
    assert latest_checkpoint(tmp_path / "run") == tmp_path / "run" / "model_000001.pt"
