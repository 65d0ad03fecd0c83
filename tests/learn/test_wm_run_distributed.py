# SPDX-License-Identifier: MIT
"""``train-wm`` under torchrun (2 gloo CPU processes): each rank trains on its own share of the recorded envs, both
take the same number of updates and end with one model, rank 0 writes the one run folder (one checkpoint, one metrics
line per logged step), a resumed 2-rank run equals an uninterrupted one, and an error on one rank stops both ranks
with that error."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # ranks.py
from ranks import run_ranks

from dreamwarp.distributed import DistContext
from dreamwarp.learn.rollouts.synthetic import write_synthetic_rollouts
from dreamwarp.learn.runners import checkpoint as ck
from dreamwarp.learn.runners.metrics_sink import read_metrics
from dreamwarp.learn.world_model.run import (
    WorldModelRunConfig,
    env_share,
    load_world_model,
)


def _cfg(rollouts: Path, steps: int) -> WorldModelRunConfig:
    return WorldModelRunConfig(rollouts=str(rollouts), preset="tiny", steps=steps, log_every=1, save_every=100)


def _train(rank: int, world: int, rollouts: str, out: str, steps: int, resume: bool, result: str, fail_at: int) -> None:
    import torch.distributed as dist

    from dreamwarp.distributed import cleanup
    from dreamwarp.learn.world_model import trainer as tr
    from dreamwarp.learn.world_model.run import train_world_model

    if fail_at and rank == 1:  # rank 1 fails in its step `fail_at`; rank 0 then waits in that step's all-reduce
        step = tr.WMTrainer.train_step
        calls = [0]

        def failing(self, batch):
            calls[0] += 1
            if calls[0] == fail_at:
                raise ValueError("a bad batch on rank 1")
            return step(self, batch)

        tr.WMTrainer.train_step = failing
    res = train_world_model(_cfg(Path(rollouts), steps), out, resume=resume)
    params = torch.cat([p.detach().reshape(-1) for p in res.model.parameters()])
    buffers = torch.cat([b.detach().double().reshape(-1) for b in res.model.buffers()])
    gathered = {}
    for k, v in {"params": params, "buffers": buffers, "step": torch.tensor([float(res.step)])}.items():
        gathered[k] = [torch.zeros_like(v) for _ in range(world)]
        dist.all_gather(gathered[k], v)
    if rank == 0:
        torch.save(gathered, result)
    cleanup()


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory):
    return write_synthetic_rollouts(tmp_path_factory.mktemp("roll") / "r", steps=20, num_envs=4, prop_dim=12,
                                    action_dim=4, image_shape=(2, 16, 16), ig_dim=6, episode_len=10)


def test_env_shares_cover_the_envs_once():
    shares = [env_share(7, DistContext(rank=r, world_size=3)) for r in range(3)]
    assert [(s.start, s.stop) for s in shares] == [(0, 2), (2, 4), (4, 7)]
    assert env_share(5, DistContext()) == slice(0, 5)
    with pytest.raises(ValueError, match="2 training envs for 3 ranks"):
        env_share(2, DistContext(rank=0, world_size=3))


def _ok(codes):
    for code, err in codes:
        assert code == 0, err[-3000:]


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
def test_two_ranks_train_one_world_model_and_resume_exactly(rollouts, tmp_path):
    out = tmp_path / "run"
    _ok(run_ranks(_train, 2, tmp_path, str(rollouts), str(out), 3, False, str(tmp_path / "a.pt"), 0))
    res = torch.load(tmp_path / "a.pt")
    assert torch.equal(*res["params"]) and torch.equal(*res["buffers"])  # one model, one set of statistics
    assert [float(s) for s in res["step"]] == [3.0, 3.0]
    files = sorted(p.name for p in out.iterdir() if not p.name.startswith("events.out"))
    assert files == ["checkpoint.pt", "config.json", "metrics.jsonl", "run.json"]  # rank 0's folder, one checkpoint
    state = ck.load_checkpoint(out / "checkpoint.pt")
    assert state["run"]["world_size"] == 2 and len(state["replay_generators"]) == 2 and len(state["rngs"]) == 2
    assert not torch.equal(state["replay_generators"][0], state["replay_generators"][1])  # seed + rank
    assert state["trainer"]["updates"] == 3
    assert [m["step"] for m in read_metrics(out)] == [1, 2, 3]  # one line per logged step, not one per rank
    saved = load_world_model(out)[0]
    assert torch.equal(torch.cat([p.detach().reshape(-1) for p in saved.parameters()]), res["params"][0])
    # 2 steps, then a resume to 3 under 2 ranks: the uninterrupted run's model exactly
    part = tmp_path / "part"
    _ok(run_ranks(_train, 2, tmp_path, str(rollouts), str(part), 2, False, str(tmp_path / "b.pt"), 0))
    _ok(run_ranks(_train, 2, tmp_path, str(rollouts), str(part), 3, True, str(tmp_path / "c.pt"), 0))
    resumed = torch.load(tmp_path / "c.pt")
    assert torch.equal(resumed["params"][0], res["params"][0]) and torch.equal(resumed["buffers"][0], res["buffers"][0])


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
def test_an_error_on_one_rank_stops_both_with_it(rollouts, tmp_path):
    (c0, e0), (c1, e1) = run_ranks(_train, 2, tmp_path, str(rollouts), str(tmp_path / "run"), 3, False,
                                   str(tmp_path / "r.pt"), 2, timeout=300)
    assert c1 == 1 and "a bad batch on rank 1" in e1  # the failing rank: its own traceback
    assert c0 == 2, e0[-2000:]  # bad input (a ValueError): status 2 on every rank, not a hang
    assert "error: rank 1 of 2 failed: ValueError: a bad batch on rank 1" in e0
    assert not (tmp_path / "r.pt").exists()


@pytest.mark.slow
def test_torchrun_with_the_c10d_rendezvous_runs_the_entry_point(rollouts, tmp_path):
    """``torchrun --nnodes 1 --rdzv-backend c10d`` (the several-node launch, on one node) of train/world_model.py."""
    import os
    import shutil
    import subprocess

    torchrun = shutil.which("torchrun") or str(Path(sys.executable).with_name("torchrun"))
    out = tmp_path / "run"
    # port 0: the agent's c10d store binds a port the OS picks and hands it to the workers (as --standalone does),
    # instead of a number found free beforehand that another test could take in between (pytest-xdist)
    cmd = [torchrun, "--nnodes", "1", "--nproc-per-node", "2", "--rdzv-backend", "c10d", "--rdzv-endpoint",
           "127.0.0.1:0", "--rdzv-conf", "is_host=1", "--rdzv-id", "test", str(Path(__file__).parents[2] / "train" / "world_model.py"),
           "--rollouts", str(rollouts), "--preset", "tiny", "--steps", "2", "--log-every", "1", "--threads", "1",
           "--out", str(out)]
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout == ""  # train-wm prints nothing on stdout, on any rank
    state = ck.load_checkpoint(out / "checkpoint.pt")
    assert state["step"] == 2 and state["run"]["world_size"] == 2
    assert [m["step"] for m in read_metrics(out)] == [1, 2]
