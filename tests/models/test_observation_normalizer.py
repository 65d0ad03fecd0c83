# SPDX-License-Identifier: MIT
"""Running observation normaliser against numpy statistics of the concatenated data."""

import numpy as np
import pytest
import torch

from dreamwarp.models.normalization import ObservationNormalizer


def test_batched_updates_match_global_statistics():
    g = torch.Generator().manual_seed(0)
    batches = [torch.randn(n, 4, generator=g) * torch.tensor([1.0, 2.0, 0.5, 3.0]) + 1.5 for n in (7, 100, 33)]
    norm = ObservationNormalizer(4)
    for b in batches:
        norm.update(b)
    x = torch.cat(batches).double().numpy()
    # rl_games starts from count 1e-4 with mean 0 / var 1: negligible against 140 samples
    assert np.allclose(norm.mean.numpy(), x.mean(0), atol=1e-5)
    assert np.allclose(norm.var.numpy(), x.var(0), rtol=1e-5)
    assert norm.count.item() == pytest.approx(140, abs=1e-3)
    y = norm(torch.tensor(x[:5], dtype=torch.float32))
    expected = (x[:5] - x.mean(0)) / np.sqrt(x.var(0) + 1e-5)
    assert np.allclose(y.numpy(), expected, atol=1e-4)


def test_clamp_and_state_dict_round_trip():
    norm = ObservationNormalizer(2)
    norm.update(torch.tensor([[0.0, 0.0], [0.0, 2.0], [0.0, 4.0]]))
    y = norm(torch.tensor([[1e6, -1e6]]))
    assert y.tolist() == [[5.0, -5.0]]
    other = ObservationNormalizer(2)
    other.load_state_dict(norm.state_dict())
    assert torch.equal(other.mean, norm.mean) and torch.equal(other.var, norm.var)
    with pytest.raises(ValueError, match="expected 2"):
        norm.update(torch.zeros(3, 5))
