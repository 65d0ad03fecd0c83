# SPDX-License-Identifier: MIT
"""torchrun-style data parallelism on the CPU (gloo, 2 processes): ranks start from different
weights and see different data, yet end identical, and the normaliser pools both ranks' samples."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

sys.path.insert(0, str(Path(__file__).parent / "learn"))  # the toy env lives in tests/learn


def _worker(rank: int, world: int, port: int, out: str) -> None:
    from ranks import rank_env

    os.environ.update(rank_env(rank, world, port))
    torch.set_num_threads(1)
    from point_mass_env import PointMassEnv

    from dreamwarp.distributed import broadcast_module, cleanup, setup
    from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig
    from dreamwarp.learn.runners.on_policy import (
        OnPolicyRunner,
        RunnerConfig,
        seed_everything,
    )
    from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

    ctx = setup("cpu")
    seed_everything(100 + rank)  # different initial weights on purpose: the broadcast must fix them
    policy = ActorCritic(6, 2, ActorCriticConfig(actor_hidden=(32,), critic_hidden=(32,)))
    broadcast_module(policy)
    ppo = PPO(policy, PPOConfig(horizon=8, minibatch_size=64, mini_epochs=2, learning_rate=1e-3), 16)
    seen: list[torch.Tensor] = []  # every observation batch this rank folds into its normaliser
    update = policy.update_normalizers
    policy.update_normalizers = lambda obs, critic_obs=None: (seen.append(obs.clone()), update(obs, critic_obs))[1]
    runner = OnPolicyRunner(PointMassEnv(16, seed=rank), ppo, RunnerConfig(seed=rank, progress_bar=False, tensorboard=False))
    runner.learn(3)
    norm = policy.actor_normalizer
    rows = {"params": torch.cat([p.detach().reshape(-1) for p in policy.parameters()]),
            "stats": torch.cat([norm.mean, norm.var, norm.count.reshape(1)]).double(),
            "obs": torch.cat(seen).double()}
    gathered = {}
    for k, v in rows.items():
        gathered[k] = [torch.zeros_like(v) for _ in range(world)]
        dist.all_gather(gathered[k], v)
    if ctx.is_main:
        torch.save(gathered, out)
    cleanup()


@pytest.mark.slow
def test_two_ranks_stay_identical_and_pool_statistics(tmp_path):
    out = tmp_path / "dist.pt"
    from ranks import rendezvous

    with rendezvous() as port:  # a store this process hosts: no free port to race for under pytest-xdist
        mp.spawn(_worker, args=(2, port, str(out)), nprocs=2, join=True)
    res = torch.load(out)
    a, b = res["params"]
    assert torch.equal(a, b)  # same update on every rank although their rollouts differ
    obs0, obs1 = res["obs"]
    assert not torch.allclose(obs0, obs1)  # the ranks saw different data
    # each rank's normaliser holds the statistics of both ranks' observations pooled (rl_games' 1e-4 start count)
    pooled = torch.cat([obs0, obs1])
    d = pooled.shape[1]
    for stats in res["stats"]:
        mean, var, count = stats[:d], stats[d:2 * d], stats[2 * d]
        assert float(count) == pytest.approx(len(pooled) + 1e-4, abs=1e-9)
        torch.testing.assert_close(mean, pooled.mean(0), rtol=1e-6, atol=1e-8)
        torch.testing.assert_close(var, pooled.var(0, unbiased=False), rtol=1e-5, atol=1e-6)
    assert len(pooled) == 2 * 16 * (8 * 3)  # 2 ranks x 16 envs x 8 steps x 3 iterations


def test_single_process_is_untouched():
    from dreamwarp.distributed import (
        DistContext,
        all_reduce_gradients,
        is_distributed,
        setup,
    )

    assert not is_distributed()
    assert setup("cpu") == DistContext()
    p = torch.nn.Parameter(torch.ones(3))
    p.grad = torch.full((3,), 2.0)
    all_reduce_gradients([p])
    assert torch.equal(p.grad, torch.full((3,), 2.0))


def test_shard_and_stop_together_of_one_process():
    from dreamwarp.distributed import DistContext, all_reduce_mean, shard, stop_together

    items = list(range(7))
    shares = [shard(items, DistContext(rank=r, world_size=3)) for r in range(3)]
    assert shares == [[0, 3, 6], [1, 4], [2, 5]]  # every item once, sizes within one
    assert shard(items, DistContext()) == items
    with pytest.raises(ValueError, match="2 clips for 3 ranks"):
        shard([0, 1], DistContext(rank=2, world_size=3))
    assert all_reduce_mean({"a": 1.5}) == {"a": 1.5}
    with pytest.raises(KeyError, match="mine"), stop_together():  # one process: the error itself, untouched
        raise KeyError("mine")
