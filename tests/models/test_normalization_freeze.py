# SPDX-License-Identifier: MIT
"""Frozen head-target normalisers (docs/student.md#frozen-head-normalisers): no update while frozen, the world model's switch, a training step
that leaves frozen statistics alone, and checkpoints that load across the flag."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
from dreamwarp.learn.world_model.trainer import WMTrainer
from dreamwarp.models.normalization import TargetNormalizer
from dreamwarp.models.wm_config import preset
from dreamwarp.models.world_model import WorldModel


def test_frozen_normalizer_keeps_its_statistics():
    norm = TargetNormalizer(2)
    norm.update(torch.tensor([[1.0, 2.0], [3.0, 6.0]]))
    mean, var, count = norm.mean.clone(), norm.var.clone(), norm.count.clone()
    norm.freeze()
    norm.update(torch.full((5, 2), 100.0))
    assert torch.equal(norm.mean, mean) and torch.equal(norm.var, var) and torch.equal(norm.count, count)
    with pytest.raises(ValueError, match="last dim"):
        norm.update(torch.zeros(3, 4))  # still checked
    norm.freeze(False)
    norm.update(torch.full((2, 2), 100.0))
    assert float(norm.count) == 4 and float(norm.mean[0]) == pytest.approx((1 + 3 + 200) / 4)


def test_world_model_freeze_survives_a_training_step_and_loads_across(one_torch_thread):
    torch.manual_seed(0)
    cfg = preset("tiny")
    model = WorldModel(cfg)
    data = synthetic_sequences(8, 4, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim)
    trainer = WMTrainer(model)
    trainer.train_step(data)  # unfrozen: the statistics move
    assert all(float(n.count) == 32 for n in model.heads.norms.values())
    model.freeze_normalizers()
    assert model.normalizers_frozen
    before = {k: v.clone() for k, v in model.state_dict().items() if ".norms." in k}
    w0 = model.heads.nets["reward"].out.weight.clone()
    trainer.train_step(data)
    after = model.state_dict()
    assert all(torch.equal(v, after[k]) for k, v in before.items())
    assert not torch.equal(w0, model.heads.nets["reward"].out.weight)  # the weights still train
    fresh = WorldModel(cfg)
    fresh.load_state_dict(model.state_dict())  # the flag is not a buffer: strict loading works both ways
    assert not fresh.normalizers_frozen
    model.load_state_dict(fresh.state_dict())
    assert model.normalizers_frozen
