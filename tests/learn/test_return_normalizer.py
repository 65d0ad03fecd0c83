# SPDX-License-Identifier: MIT
"""The EMA 5-95 percentile return normaliser against numpy percentiles and hand-computed EMAs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dreamwarp.learn.algorithms.return_normalizer import (
    PercentileReturnNormalizer,
    ReturnNormConfig,
)


def test_one_update_from_zero_and_the_scale_floor():
    norm = PercentileReturnNormalizer()  # decay 0.99, max 1
    norm.update(torch.arange(101.0))  # P5 = 5, P95 = 95 exactly
    torch.testing.assert_close(norm.low, torch.tensor(0.05))
    torch.testing.assert_close(norm.high, torch.tensor(0.95))
    assert float(norm.scale) == 1.0  # 0.9 < 1 / max: returns are never scaled up


def test_emas_follow_numpy_percentiles():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 10.0, size=(15, 40)).astype(np.float32) for _ in range(3)]
    norm = PercentileReturnNormalizer(ReturnNormConfig(decay=0.5))
    low = high = 0.0
    for b in batches:
        norm.update(torch.from_numpy(b))
        low = 0.5 * low + 0.5 * np.percentile(b, 5)
        high = 0.5 * high + 0.5 * np.percentile(b, 95)
    assert float(norm.low) == pytest.approx(low, rel=1e-5)
    assert float(norm.high) == pytest.approx(high, rel=1e-5)
    assert float(norm.scale) == pytest.approx(high - low, rel=1e-5)  # a spread of ~33 > 1


def test_state_round_trip_and_bad_config():
    a = PercentileReturnNormalizer()
    a.update(torch.linspace(-50, 50, 64))
    b = PercentileReturnNormalizer()
    b.load_state_dict(a.state_dict())
    assert float(b.scale) == float(a.scale)
    with pytest.raises(ValueError, match="perclo"):
        ReturnNormConfig(perclo=95.0, perchi=5.0)
