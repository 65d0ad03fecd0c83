# SPDX-License-Identifier: MIT
"""torchrun-style data parallelism on the CPU (gloo, 2 processes): ranks start from different
weights and see different data, yet end identical, and the normaliser pools both ranks' samples."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

sys.path.insert(0, str(Path(__file__).parent))


def _worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from point_mass_env import PointMassEnv

    from dreamwarp.learn.actor_critic import ActorCritic, ActorCriticConfig
    from dreamwarp.learn.distributed import broadcast_module, cleanup, setup
    from dreamwarp.learn.ppo import PPO, PPOConfig
    from dreamwarp.learn.runner import OnPolicyRunner, RunnerConfig, seed_everything

    ctx = setup("cpu")
    seed_everything(100 + rank)  # different initial weights on purpose: the broadcast must fix them
    policy = ActorCritic(6, 2, ActorCriticConfig(actor_hidden=(32,), critic_hidden=(32,)))
    broadcast_module(policy)
    ppo = PPO(policy, PPOConfig(horizon=8, minibatch_size=64, mini_epochs=2, learning_rate=1e-3), 16)
    runner = OnPolicyRunner(PointMassEnv(16, seed=rank), ppo, RunnerConfig(seed=rank, progress_bar=False, tensorboard=False))
    runner.learn(3)
    flat = torch.cat([p.detach().reshape(-1) for p in policy.parameters()])
    norm = policy.actor_normalizer
    gathered = [torch.zeros_like(flat) for _ in range(world)]
    dist.all_gather(gathered, flat)
    if ctx.is_main:
        torch.save({"params": gathered, "count": float(norm.count), "mean": norm.mean.clone()}, out)
    cleanup()


def test_two_ranks_stay_identical_and_pool_statistics(tmp_path):
    out = tmp_path / "dist.pt"
    port = 29500 + os.getpid() % 1000
    mp.spawn(_worker, args=(2, port, str(out)), nprocs=2, join=True)
    res = torch.load(out)
    a, b = res["params"]
    assert torch.equal(a, b)  # same update on every rank although their rollouts differ
    # the observation normaliser counted both ranks' samples: 2 ranks x 16 envs x (8 steps x 3 iterations + reset)
    assert res["count"] > 2 * 16 * 8 * 3


def test_single_process_is_untouched():
    from dreamwarp.learn.distributed import DistContext, all_reduce_gradients, is_distributed, setup

    assert not is_distributed()
    assert setup("cpu") == DistContext()
    p = torch.nn.Parameter(torch.ones(3))
    p.grad = torch.full((3,), 2.0)
    all_reduce_gradients([p])
    assert torch.equal(p.grad, torch.full((3,), 2.0))
