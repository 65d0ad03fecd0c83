# SPDX-License-Identifier: MIT
"""Running normalisers: the world model's head targets (:class:`TargetNormalizer`) and the policies' observations
(:class:`ObservationNormalizer`).

TargetNormalizer. Running per-dimension target normaliser for the world model's regression heads.

The heads predict normalised targets (x - mean) / std, so world-frame quantities of any scale (object positions
metres away from the origin, velocities) can be fit; ``denormalize`` maps predictions back to target units.
Statistics live in buffers (saved with the model) and are updated on device without host syncs.

``freeze()`` stops the updates (docs/student.md#frozen-head-normalisers: a student reads the heads' *normalised* predictions, so their units
must not drift while it trains). The flag is a plain attribute, not a buffer: checkpoints of frozen and unfrozen
normalisers load into each other, and whoever freezes (the student's algorithm) sets it again after loading.

ObservationNormalizer. Running observation normaliser (rl_games ``RunningMeanStd``, InterMimic normalize_input; docs/training.md#actor-critic).

y = clamp((x - mean) / sqrt(var + eps), -clip, clip) with eps 1e-5 and clip 5. Statistics are
merged with the parallel (Chan et al.) update of a batch's mean and variance; they live in
buffers, so they travel in the module's ``state_dict`` (and hence in checkpoints), and a frozen
teacher keeps its own. Deviation from rl_games: statistics are updated once per collected
observation (as rsl_rl does), not per PPO minibatch forward pass.
"""

from __future__ import annotations

import torch
from torch import nn

from dreamwarp.distributed import all_reduce_moments, is_distributed


class TargetNormalizer(nn.Module):
    """Per-dimension running mean / variance (Chan et al. parallel update) over the last dim of the data.

    Args:
        dim: width of the normalised vectors.
        min_std: floor of the std, in target units (a constant dimension normalises to 0, never to inf).
        max_count: the accumulated count saturates here, so later batches keep a weight of at least
            batch / max_count (a slowly forgetting average for a drifting data distribution).
    """

    def __init__(self, dim: int, min_std: float = 1e-2, max_count: float = 1e6) -> None:
        super().__init__()
        if dim < 1 or min_std <= 0 or max_count < 1:
            raise ValueError(f"TargetNormalizer: need dim >= 1, min_std > 0, max_count >= 1 (got {dim}, {min_std}, {max_count})")
        self.dim = dim
        self.min_std = float(min_std)
        self.max_count = float(max_count)
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.frozen = False  # freeze(): update() leaves the statistics as they are

    def freeze(self, frozen: bool = True) -> None:
        """Stop (or, with False, resume) folding batches into the statistics."""
        self.frozen = bool(frozen)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch x [..., dim] into the statistics (the first batch replaces the initial mean 0, var 1);
        a no-op while frozen (the shape is still checked)."""
        if x.shape[-1] != self.dim:
            raise ValueError(f"TargetNormalizer.update: last dim {x.shape[-1]} != {self.dim}")
        if self.frozen:
            return
        flat = x.reshape(-1, self.dim).to(torch.float64)
        if is_distributed():  # torchrun: the batch is every rank's rows, so all ranks keep equal statistics
            n_t, b_mean, b_var = all_reduce_moments(flat)
            n = float(n_t)  # one host read per update of the (offline / periodic) world-model trainer
        else:
            n = float(flat.shape[0])
            if n == 0:
                return
            b_mean = flat.mean(0)
            b_var = flat.var(0, unbiased=False)
        if n == 0:
            return
        total = self.count + n
        delta = b_mean - self.mean
        new_mean = self.mean + delta * (n / total)
        m2 = self.var * self.count + b_var * n + delta.square() * (self.count * n / total)
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.copy_(torch.clamp(total, max=self.max_count))

    @property
    def std(self) -> torch.Tensor:
        """[dim] float32 std, floored at min_std."""
        return self.var.sqrt().clamp_min(self.min_std).float()

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """(x - mean) / std over the last dim, in x's dtype."""
        return ((x - self.mean.to(x.dtype)) / self.std.to(x.dtype))

    def denormalize(self, y: torch.Tensor) -> torch.Tensor:
        """Inverse of normalize: y std + mean."""
        return y * self.std.to(y.dtype) + self.mean.to(y.dtype)

    def extra_repr(self) -> str:
        return f"dim={self.dim}, min_std={self.min_std}, max_count={self.max_count:g}, frozen={self.frozen}"


class ObservationNormalizer(nn.Module):
    """Per-feature running mean/variance over the last dim; input [..., D]."""

    def __init__(self, dim: int, eps: float = 1e-5, clip: float = 5.0) -> None:
        super().__init__()
        if dim <= 0:
            raise ValueError(f"ObservationNormalizer needs a positive feature size, got {dim}")
        self.dim, self.eps, self.clip = dim, eps, clip
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))  # rl_games epsilon count

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the statistics of a batch [..., D]."""
        if x.shape[-1] != self.dim:
            raise ValueError(f"ObservationNormalizer: input has {x.shape[-1]} features, expected {self.dim}")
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
