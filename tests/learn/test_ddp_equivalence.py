# SPDX-License-Identifier: MIT
"""Data parallelism computes the one-process step: two gloo ranks (CPU, a ``file://`` rendezvous in the test's
folder), each given half of a batch's sequences, take one world-model trainer step (``WMTrainer.train_step``: our
gradient all-reduce, :func:`dreamwarp.distributed.all_reduce_gradients`, and the pooled target normalisers); the
gradients they step with, their weights after the step and their normaliser statistics equal one process's step on
the whole batch.

The world model's loss is a mean over the batch's [T, B] samples, so the mean of the two halves' gradients is the
whole batch's gradient: a sum without the division by the world size is twice it and fails. The RSSM's posterior
draw is replaced by its mode in every process (the same straight-through gradient path, no random numbers), since
the two ranks' random streams cannot reproduce one process's draws for the same rows. (PPO's update is not
compared this way: it normalises the advantages over each rank's own rollout, as rsl_rl does, so its two-rank
step is not the one-process step on the pooled rollout by design.)"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

T, B, WORLD = 8, 4, 2  # time steps, sequences in the whole batch, ranks (each gets B / WORLD sequences)
# normwise relative error allowed: float32 sums in another order measured 2e-7 (gradients), 1e-9 (weights); a
# missing 1/world_size is an error of 1 (twice the gradient)
REL = 1e-5


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    """||a - b|| / ||b|| in float64."""
    return float((a.double() - b.double()).norm() / b.double().norm())


def _mode_draws(monkeypatch: pytest.MonkeyPatch) -> None:
    """The RSSM draws its posterior/prior one-hots as their modes (straight-through; see the module docstring)."""
    import dreamwarp.models.rssm as rssm
    from dreamwarp.models.distributions import mode_onehot

    monkeypatch.setattr(rssm, "sample_onehot", lambda probs, generator=None: mode_onehot(probs))


def _batch() -> dict[str, torch.Tensor]:
    """The whole batch [T, B, ...] (the tiny preset's fields)."""
    from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
    from dreamwarp.models.wm_config import preset

    cfg = preset("tiny")
    return synthetic_sequences(T, B, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim,
                               episode_len=5, seed=3)


def _step(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """One trainer step of the tiny world model from seed 0's weights -> the gradients it stepped with, the
    weights after it, the buffers (normaliser statistics) and the reported gradient norm, each flat."""
    from dreamwarp.learn.world_model.trainer import WMTrainer
    from dreamwarp.models.wm_config import preset
    from dreamwarp.models.world_model import WorldModel

    torch.manual_seed(0)
    model = WorldModel(preset("tiny"))
    terms = WMTrainer(model, compile=False).train_step(batch)
    params = list(model.parameters())
    return {"grad": torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params]),
            "params": torch.cat([p.detach().reshape(-1) for p in params]),
            "buffers": torch.cat([b.detach().double().reshape(-1) for b in model.buffers()]),
            "grad_norm": terms["grad_norm"].reshape(1), "clip": torch.tensor([model.cfg.optim.grad_clip])}


def _worker(rank: int, world: int, rdv: str, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{rdv}", rank=rank, world_size=world)
    try:
        _mode_draws(pytest.MonkeyPatch())  # this rank's own process: undone when it exits
        share = B // world
        batch = {k: v[:, rank * share:(rank + 1) * share].contiguous() for k, v in _batch().items()}
        torch.save(_step(batch), f"{out}.{rank}")
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_a_two_rank_step_is_the_one_process_step_on_the_whole_batch(tmp_path: Path, monkeypatch):
    out = tmp_path / "rank.pt"
    mp.spawn(_worker, args=(WORLD, str(tmp_path / "rendezvous"), str(out)), nprocs=WORLD, join=True)
    ranks = [torch.load(f"{out}.{r}") for r in range(WORLD)]
    _mode_draws(monkeypatch)  # this process: the same draws as the ranks
    batch = _batch()
    whole = _step(batch)
    # the test can tell: each half alone steps with a gradient far from the whole batch's
    share = B // WORLD
    halves = [_step({k: v[:, r * share:(r + 1) * share].contiguous() for k, v in batch.items()})["grad"]
              for r in range(WORLD)]
    for h in halves:
        assert _rel(h, whole["grad"]) > 1e-2  # measured: 4 %, 2000 x REL
    # below the clip norm, so the clip cannot hide a wrong gradient scale
    assert float(whole["grad_norm"]) < float(whole["clip"])
    for r, got in enumerate(ranks):
        for key in ("grad", "grad_norm", "params", "buffers"):
            assert _rel(got[key], whole[key]) < REL, (r, key, _rel(got[key], whole[key]))
