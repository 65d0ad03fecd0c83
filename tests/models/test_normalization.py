# SPDX-License-Identifier: MIT
"""Running target normaliser: statistics against a direct computation, round trip, std floor, forgetting."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.models.normalization import TargetNormalizer


def test_running_stats_equal_whole_data_stats():
    torch.manual_seed(0)
    norm = TargetNormalizer(3, min_std=1e-6)
    parts = [torch.randn(n, 3) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -40.0, 0.5]) for n in (7, 30, 1, 12)]
    for p in parts:
        norm.update(p)
    allx = torch.cat(parts).double()
    assert torch.allclose(norm.mean, allx.mean(0), atol=1e-9)
    assert torch.allclose(norm.var, allx.var(0, unbiased=False), atol=1e-9)
    assert float(norm.count) == 50


def test_round_trip_and_unit_scale():
    torch.manual_seed(1)
    norm = TargetNormalizer(13)
    x = torch.randn(4, 5, 13) * 3 + 7  # [T, B, 13]: world-frame values far from 0
    norm.update(x)
    y = norm.normalize(x)
    assert torch.allclose(norm.denormalize(y), x, atol=1e-5)
    flat = y.reshape(-1, 13)
    assert torch.allclose(flat.mean(0), torch.zeros(13), atol=1e-5)
    assert torch.allclose(flat.std(0, unbiased=False), torch.ones(13), atol=1e-4)


def test_constant_dimension_uses_std_floor():
    norm = TargetNormalizer(2, min_std=0.01)
    x = torch.stack([torch.full((10,), 3.0), torch.arange(10.0)], -1)
    norm.update(x)
    assert float(norm.std[0]) == pytest.approx(0.01)
    assert torch.allclose(norm.normalize(x)[:, 0], torch.zeros(10))
    assert torch.isfinite(norm.normalize(torch.tensor([[4.0, 0.0]]))).all()


def test_count_saturates_so_new_data_keeps_weight():
    norm = TargetNormalizer(1, max_count=100)
    norm.update(torch.zeros(1000, 1))
    assert float(norm.count) == 100
    norm.update(torch.ones(100, 1))
    assert float(norm.mean[0]) == pytest.approx(0.5)  # 100 old (saturated) + 100 new


def test_state_dict_round_trip_and_shape_error():
    a = TargetNormalizer(4)
    a.update(torch.randn(20, 4))
    b = TargetNormalizer(4)
    b.load_state_dict(a.state_dict())
    assert torch.equal(a.mean, b.mean) and torch.equal(a.var, b.var)
    with pytest.raises(ValueError, match="last dim"):
        a.update(torch.randn(3, 5))
