# SPDX-License-Identifier: MIT
"""The world-model trainer under torchrun (gloo, 2 CPU processes): ranks that start from different
weights and train on different data end identical (gradients averaged, normaliser statistics pooled,
a batch skipped on one rank skipped on all), and the pooled statistics equal those of both ranks' rows."""

from __future__ import annotations

import os

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def _worker(rank: int, world: int, port: int, out: str) -> None:
    from ranks import rank_env

    os.environ.update(rank_env(rank, world, port))
    torch.set_num_threads(1)
    from dreamwarp.distributed import broadcast_module, cleanup, setup
    from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
    from dreamwarp.learn.world_model.trainer import WMTrainer
    from dreamwarp.models.wm_config import preset
    from dreamwarp.models.world_model import WorldModel

    setup("cpu")
    cfg = preset("tiny")
    torch.manual_seed(100 + rank)  # different initial weights on purpose: the broadcast must fix them
    model = WorldModel(cfg)
    broadcast_module(model)
    trainer = WMTrainer(model)
    data = synthetic_sequences(12, 3, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim, episode_len=6, seed=rank)  # each rank its own data [T, B]
    batches = [{k: v[:8] for k, v in data.items()}, {k: v[4:12] for k, v in data.items()}]
    if rank == 1:  # a NaN on one rank only: both ranks must skip that update
        nan = {k: v.clone() for k, v in batches[1].items()}
        nan["prop"][2, 1, 0] = float("nan")
        batches.insert(1, nan)
    else:
        batches.insert(1, {k: v.clone() for k, v in batches[0].items()})
    for b in batches:
        trainer.train_step(b)
    norm = model.heads.norms["obj_state"]
    params = torch.cat([p.detach().reshape(-1) for p in model.parameters()])
    rows = {"params": params, "skipped": torch.tensor([float(trainer.skipped), float(trainer.updates)]),
            "buffers": torch.cat([b.detach().double().reshape(-1) for b in model.buffers()]),
            "obj_norm": torch.cat([norm.mean, norm.var, norm.count.reshape(1)])}
    gathered = {}
    for k, v in rows.items():
        gathered[k] = [torch.zeros_like(v) for _ in range(world)]
        dist.all_gather(gathered[k], v)
    if rank == 0:
        torch.save({"gathered": gathered}, out)
    cleanup()


@pytest.mark.slow
def test_two_ranks_train_one_world_model(tmp_path):
    out = tmp_path / "ranks.pt"
    from ranks import rendezvous

    with rendezvous() as port:  # a store this process hosts: no free port to race for under pytest-xdist
        mp.spawn(_worker, args=(2, port, str(out)), nprocs=2, join=True)
    res = torch.load(out)["gathered"]
    p0, p1 = res["params"]
    assert torch.equal(p0, p1), "ranks ended with different world-model weights"
    b0, b1 = res["buffers"]
    assert torch.equal(b0, b1), "ranks ended with different normaliser statistics"
    s0, s1 = res["skipped"]
    assert s0.tolist() == s1.tolist() == [1.0, 2.0]  # the NaN batch of rank 1 was skipped on both ranks
    # the obj-state target statistics are those of every row both ranks trained on (their two finite batches)
    from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
    from dreamwarp.models.wm_config import preset

    cfg = preset("tiny")
    rows = []
    for rank in range(2):
        d = synthetic_sequences(12, 3, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim, episode_len=6, seed=rank)["obj_state"].double()
        rows += [d[:8].reshape(-1, 13), d[4:12].reshape(-1, 13)]
    allrows = torch.cat(rows)
    n0 = res["obj_norm"][0]
    torch.testing.assert_close(n0[:13], allrows.mean(0))
    torch.testing.assert_close(n0[13:26], allrows.var(0, unbiased=False))
    assert n0[26].item() == allrows.shape[0]
