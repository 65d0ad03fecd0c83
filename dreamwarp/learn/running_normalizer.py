# SPDX-License-Identifier: MIT
"""Running observation normaliser (rl_games ``RunningMeanStd``, InterMimic normalize_input; docs/training.md#actor-critic).

y = clamp((x - mean) / sqrt(var + eps), -clip, clip) with eps 1e-5 and clip 5. Statistics are
merged with the parallel (Chan et al.) update of a batch's mean and variance; they live in
buffers, so they travel in the module's ``state_dict`` (and hence in checkpoints), and a frozen
teacher keeps its own. Deviation from rl_games: statistics are updated once per collected
observation (as rsl_rl does), not per PPO minibatch forward pass.
"""

from __future__ import annotations

import torch
from torch import nn

from dreamwarp.learn.distributed import all_reduce_moments, is_distributed


class RunningNormalizer(nn.Module):
    """Per-feature running mean/variance over the last dim; input [..., D]."""

    def __init__(self, dim: int, eps: float = 1e-5, clip: float = 5.0) -> None:
        super().__init__()
        if dim <= 0:
            raise ValueError(f"RunningNormalizer needs a positive feature size, got {dim}")
        self.dim, self.eps, self.clip = dim, eps, clip
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))  # rl_games epsilon count

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the statistics of a batch [..., D]."""
        if x.shape[-1] != self.dim:
            raise ValueError(f"RunningNormalizer: input has {x.shape[-1]} features, expected {self.dim}")
        x = x.reshape(-1, self.dim).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        if is_distributed():  # torchrun: every rank merges the statistics of all ranks' batches
            n, b_mean, b_var = all_reduce_moments(x)
        else:
            b_mean = x.mean(0)
            b_var = x.var(0, unbiased=False)
        delta = b_mean - self.mean
        total = self.count + n
        new_mean = self.mean + delta * (n / total)
        m2 = self.var * self.count + b_var * n + delta**2 * (self.count * n / total)
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised and clamped [..., D] (same dtype as x)."""
        mean = self.mean.to(x.dtype)
        std = torch.sqrt(self.var.to(x.dtype) + self.eps)
        return ((x - mean) / std).clamp(-self.clip, self.clip)
