# SPDX-License-Identifier: MIT
"""The student under torchrun (2 gloo CPU processes, the real HoiEnv): each rank simulates its own share of the
teacher's clips, both ranks take the same number of policy and world-model updates and end with the same student and
world model (weights and normalisers), and rank 0 alone writes the run (one checkpoint, one metrics line per
iteration)."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # ranks.py
from ranks import run_ranks

from dreamwarp.learn.runners.best_checkpoint import BEST_CHECKPOINT, BEST_META
from dreamwarp.learn.runners.checkpoint import checkpoints, latest_checkpoint
from dreamwarp.learn.runners.metrics_sink import read_metrics

ITERATIONS = 3  # the tiny world model's replay (length 8 + 1) is ready after 3 iterations of 4 steps


def _flat(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([t.detach().double().reshape(-1) for t in list(module.parameters()) + list(module.buffers())])


def _train(rank: int, world: int, teacher: str, out: str, result: str) -> None:
    import torch.distributed as dist

    from dreamwarp.distributed import cleanup
    from dreamwarp.learn.runners.student import StudentRunConfig, train_student

    cfg = StudentRunConfig.from_preset("tiny", teachers=[teacher], num_envs=2, iterations=ITERATIONS,
                                       save_interval=ITERATIONS, episode_length=12)
    a = cfg.algorithm
    cfg = dataclasses.replace(cfg, algorithm=dataclasses.replace(
        a, ppo=dataclasses.replace(a.ppo, horizon=4, minibatch_size=8, mini_epochs=1),
        rl=dataclasses.replace(a.rl, warmup=1, ramp=1), wm=dataclasses.replace(a.wm, warmup_env_steps=8)))
    runner = train_student(cfg, out)
    alg = runner.alg
    rows = {"policy": _flat(alg.policy), "wm": _flat(alg.wm.model),
            "counts": torch.tensor([float(alg.iteration), float(alg.wm.trainer.updates)], dtype=torch.float64)}
    gathered = {}
    for k, v in rows.items():
        gathered[k] = [torch.zeros_like(v) for _ in range(world)]
        dist.all_gather(gathered[k], v)
    names: list = [None] * world
    dist.all_gather_object(names, sorted(set(runner.env.motion.names)))
    gathered["clips"] = names
    if rank == 0:
        torch.save(gathered, result)
    cleanup()


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
@pytest.mark.timeout(1800)
def test_two_ranks_train_one_student(tiny_teacher_run, tmp_path):
    teacher = str(latest_checkpoint(tiny_teacher_run))
    out = tmp_path / "run"
    for code, err in run_ranks(_train, 2, tmp_path, teacher, str(out), str(tmp_path / "res.pt"), timeout=1700):
        assert code == 0, err[-3000:]
    res = torch.load(tmp_path / "res.pt")
    assert torch.equal(*res["policy"]), "the ranks' students differ"
    assert torch.equal(*res["wm"]), "the ranks' world models differ"
    (it0, wm0), (it1, wm1) = (c.tolist() for c in res["counts"])
    assert it0 == it1 == ITERATIONS and wm0 == wm1 > 0  # the same policy and world-model updates on both
    c0, c1 = res["clips"]
    assert c0 and c1 and not set(c0) & set(c1)  # each rank its own share of the clips
    assert [p.name for p in checkpoints(out)] == [f"model_{ITERATIONS:06d}.pt"]  # one periodic checkpoint (rank 0's)
    assert not (out / BEST_CHECKPOINT).exists() or (out / BEST_META).is_file()  # a best, if any, with its record
    assert [m["iteration"] for m in read_metrics(out)] == list(range(1, ITERATIONS + 1))
    saved = json.loads((out / "config.json").read_text())
    assert saved["seed"] == 0 and saved["device"] == "cpu"  # the run's config, not a rank's
    state = torch.load(out / f"model_{ITERATIONS:06d}.pt", weights_only=False)
    ckpt_policy = torch.cat([v.double().reshape(-1) for v in state["algorithm"]["policy"].values()])
    assert ckpt_policy.numel() > 0 and torch.isfinite(ckpt_policy).all()
