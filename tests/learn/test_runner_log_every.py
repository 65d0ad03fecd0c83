# SPDX-License-Identifier: MIT
"""RunnerConfig.log_every: statistics go to the host (and metrics.jsonl) every K iterations only, and the metrics of
those iterations are the ones a run logging every iteration writes."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the toy env lives beside the tests (import-mode=importlib)
from point_mass_env import PointMassEnv  # noqa: E402

from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig
from dreamwarp.learn.runners.on_policy import OnPolicyRunner, RunnerConfig, seed_everything
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

NET = ActorCriticConfig(actor_hidden=(32, 32), critic_hidden=(32, 32), activation="elu", init_log_std=-0.7)
PPO_CFG = PPOConfig(horizon=16, minibatch_size=128, mini_epochs=2, learning_rate=1e-3)


def _run(tmp_path: Path, log_every: int, iterations: int) -> tuple[OnPolicyRunner, list[dict], int]:
    seed_everything(0)
    env = PointMassEnv(16, seed=0)
    ppo = PPO(ActorCritic(6, 2, NET), PPO_CFG, 16)
    cfg = RunnerConfig(seed=0, save_interval=500, progress_bar=False, tensorboard=False, log_every=log_every)
    runner = OnPolicyRunner(env, ppo, cfg, log_dir=tmp_path / f"k{log_every}")
    transfers = []
    to_host = runner._to_host
    runner._to_host = lambda pending: transfers.append(1) or to_host(pending)
    runner.learn(iterations)
    lines = [json.loads(x) for x in (tmp_path / f"k{log_every}" / "metrics.jsonl").read_text().splitlines()]
    return runner, lines, len(transfers)


def test_log_every_writes_the_same_metrics_for_the_logged_iterations(tmp_path, one_torch_thread):
    _, every, n_every = _run(tmp_path, 1, 7)
    runner, sparse, n_sparse = _run(tmp_path, 3, 7)
    assert [m["iteration"] for m in every] == list(range(1, 8)) and n_every == 7
    assert [m["iteration"] for m in sparse] == [3, 6, 7] and n_sparse == 3  # every 3rd and the last
    assert [h["reward/mean_step"] for h in runner.history] == [m["reward/mean_step"] for m in sparse]
    by_it = {m["iteration"]: m for m in every}
    for m in sparse:
        ref = by_it[m["iteration"]]
        keys = {k for k in ref if not k.startswith("perf/")}
        assert keys == {k for k in m if not k.startswith("perf/")} and "episode/return" in keys
        for k in keys:
            assert m[k] == pytest.approx(ref[k], rel=1e-5, abs=1e-7), (m["iteration"], k)
    # the runs are not trivially equal: the metrics change between the logged iterations
    assert by_it[3]["reward/mean_step"] != by_it[6]["reward/mean_step"]


def test_log_every_must_be_positive():
    with pytest.raises(ValueError, match="log_every must be >= 1"):
        RunnerConfig(log_every=0)
