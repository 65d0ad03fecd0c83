# SPDX-License-Identifier: MIT
"""DreamerV3's return normaliser: EMAs of the 5th and 95th percentiles of the lambda-returns (docs/student.md#dreamer-baseline).

v1 (``jaxutils.Moments``, impl ``perc_ema``; decay 0.99, max 1.0, perclo 5, perchi 95): per update

    low  <- decay low  + (1 - decay) quantile(R, 0.05)
    high <- decay high + (1 - decay) quantile(R, 0.95)           (both start at 0, no bias correction)
    scale = max(1 / max, high - low)

and the actor's advantage is (R - v) / scale: returns are scaled down when their spread exceeds 1, never up.
Quantiles interpolate linearly (as ``jnp.percentile``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class ReturnNormConfig:
    decay: float = 0.99  # v1 retnorm.decay
    max: float = 1.0  # v1 retnorm.max: the scale is at least 1 / max
    perclo: float = 5.0  # v1 retnorm.perclo
    perchi: float = 95.0  # v1 retnorm.perchi

    def __post_init__(self) -> None:
        if not 0.0 <= self.decay < 1.0 or self.max <= 0 or not 0.0 <= self.perclo < self.perchi <= 100.0:
            raise ValueError(f"ReturnNormConfig: needs 0 <= decay < 1, max > 0, 0 <= perclo < perchi <= 100, got {self}")


class PercentileReturnNormalizer(nn.Module):
    """EMA percentile range of the returns; ``update(R)`` then ``scale`` (a 0-d tensor, detached)."""

    def __init__(self, cfg: ReturnNormConfig = ReturnNormConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("low", torch.zeros(()))
        self.register_buffer("high", torch.zeros(()))

    @torch.no_grad()
    def update(self, returns: torch.Tensor) -> None:
        """Fold a batch of returns (any shape) into the EMAs."""
        x = returns.detach().float().flatten()
        q = torch.quantile(x, torch.tensor([self.cfg.perclo / 100.0, self.cfg.perchi / 100.0], device=x.device))
        d = self.cfg.decay
        self.low.mul_(d).add_((1.0 - d) * q[0])
        self.high.mul_(d).add_((1.0 - d) * q[1])

    @property
    def offset(self) -> torch.Tensor:
        return self.low.detach()

    @property
    def scale(self) -> torch.Tensor:
        """max(1 / max, high - low)."""
        return torch.clamp(self.high - self.low, min=1.0 / self.cfg.max).detach()
