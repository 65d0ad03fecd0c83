# SPDX-License-Identifier: MIT
"""World-model config: presets, JSON round trip, clear errors."""

from __future__ import annotations

import pytest

from dreamwarp.models.wm_batch import check_fields, fields_for
from dreamwarp.models.wm_config import WorldModelConfig, preset


def test_presets_and_reference_values():
    d = preset("default")
    assert (d.rssm.deter, d.rssm.hidden, d.rssm.stoch, d.rssm.classes) == (128, 128, 32, 8)
    assert (d.loss.dyn_scale, d.loss.rep_scale, d.loss.free_nats, d.rssm.unimix) == (0.5, 0.1, 1.0, 0.01)
    assert (d.optim.lr, d.optim.eps, d.optim.grad_clip) == (1e-4, 1e-8, 1000.0)
    assert (d.replay.capacity, d.replay.batch, d.replay.length, d.replay.warmup_env_steps) == (64, 8, 16, 8192)
    assert d.action_dim == 153 and d.image_stages == 3
    assert preset("tiny").image_stages == 2
    assert preset("gpu").rssm.deter > d.rssm.deter
    with pytest.raises(ValueError, match="unknown world-model preset"):
        preset("huge")


def test_json_round_trip(tmp_path):
    cfg = preset("tiny", action_dim=7)
    cfg.rssm.recurrent = False
    cfg.to_json(tmp_path / "c.json")
    back = WorldModelConfig.from_json(tmp_path / "c.json")
    assert back == cfg and back.rssm.recurrent is False and back.action_dim == 7


def test_unknown_and_bad_values_are_errors():
    d = preset("tiny").to_dict()
    d["rssm"]["detre"] = 3
    with pytest.raises(ValueError, match="detre"):
        WorldModelConfig.from_dict(d)
    with pytest.raises(ValueError, match="image_size"):
        WorldModelConfig(encoder=preset("tiny").encoder.__class__(image_size=24, min_res=4))
    with pytest.raises(ValueError, match="feature.source"):
        WorldModelConfig.from_dict(preset("tiny").to_dict() | {"feature": {"source": "both"}})


def test_check_fields_names_the_bad_field():
    import torch

    cfg = preset("tiny")
    spec = fields_for(cfg)
    good = {k: torch.zeros(3, *fs.shape, dtype=torch.bool if fs.kind == "bool" else torch.float32) for k, fs in spec.items()}
    check_fields(good, spec, (3,), "here")
    bad = dict(good, prop=torch.zeros(3, 5))
    with pytest.raises(ValueError, match="'prop' has shape"):
        check_fields(bad, spec, (3,), "here")
    with pytest.raises(ValueError, match="is_first' must be bool"):
        check_fields(dict(good, is_first=torch.zeros(3)), spec, (3,), "here")
    with pytest.raises(ValueError, match="missing fields"):
        check_fields({k: v for k, v in good.items() if k != "ig"}, spec, (3,), "here")
