# SPDX-License-Identifier: MIT
"""Symlog two-hot distribution over fixed bins: the DreamerV3 critic's output (docs/student.md#dreamer-baseline, v1 ``symlog_disc``).

v1 (danijar/dreamerv3 84ecf19, ``jaxutils.DiscDist``): 255 bins spaced uniformly in symlog space over [-20, 20]; a
scalar target y is encoded as the two-hot vector of symlog(y) on its two neighbouring bins (weights by linear
distance, summing to 1), the loss is the cross-entropy -sum(twohot * log_softmax(logits)), and the prediction is
symexp(sum(softmax(logits) * bins)). Shapes: logits [..., K], targets and means [...].
"""

from __future__ import annotations

import torch

from dreamwarp.models.distributions import symexp, symlog


class SymlogTwoHot:
    """Encoding, mean and log-likelihood of a symlog two-hot distribution with ``bins`` bins over [low, high]."""

    def __init__(self, bins: int = 255, low: float = -20.0, high: float = 20.0) -> None:
        if bins < 2 or not low < high:
            raise ValueError(f"SymlogTwoHot: needs bins >= 2 and low < high, got bins={bins}, [{low}, {high}]")
        self.num_bins, self.low, self.high = bins, low, high

    def bins(self, device: torch.device | str | None = None) -> torch.Tensor:
        """The bin centres in symlog space [K]."""
        return torch.linspace(self.low, self.high, self.num_bins, device=device)

    def encode(self, target: torch.Tensor) -> torch.Tensor:
        """Two-hot weights [..., K] of symlog(target [...]); values outside the range go to the end bin."""
        b = self.bins(target.device)
        x = symlog(target.float()).clamp(self.low, self.high)
        above = torch.bucketize(x, b, right=False).clamp(1, self.num_bins - 1)  # first bin >= x (x > low: >= 1)
        below = above - 1
        w_above = ((x - b[below]) / (b[above] - b[below])).clamp(0.0, 1.0)
        out = torch.zeros(*x.shape, self.num_bins, device=x.device, dtype=x.dtype)
        out.scatter_(-1, below.unsqueeze(-1), (1.0 - w_above).unsqueeze(-1))
        out.scatter_add_(-1, above.unsqueeze(-1), w_above.unsqueeze(-1))
        return out

    def mean(self, logits: torch.Tensor) -> torch.Tensor:
        """symexp(E_softmax[bins]) [...]."""
        return symexp((torch.softmax(logits.float(), -1) * self.bins(logits.device)).sum(-1))

    def log_prob(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """sum_k twohot_k(target) log softmax_k(logits) [...] (the negative of the critic's per-sample loss)."""
        return (self.encode(target.detach()) * torch.log_softmax(logits.float(), -1)).sum(-1)
