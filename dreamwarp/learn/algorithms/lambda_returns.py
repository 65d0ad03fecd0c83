# SPDX-License-Identifier: MIT
"""TD(lambda) returns of an imagined trajectory (DreamerV3 v1 ``VFunction.score``, docs/student.md#dreamer-baseline: lambda 0.95).

Index k = 0..H over the trajectory's H + 1 states; reward[k] and disc[k] belong to the transition k -> k + 1
(the reward predicted for state k + 1, disc = gamma * cont(k + 1)):

    R_H = v_H,    R_k = r_k + d_k ((1 - lambda) v_{k+1} + lambda R_{k+1})      k = H-1 .. 0

Returns R_0..R_{H-1} [H, ...]. Gradients flow through every input (the actor's loss backpropagates through them).
"""

from __future__ import annotations

import torch


def lambda_returns(reward: torch.Tensor, disc: torch.Tensor, value: torch.Tensor, lam: float) -> torch.Tensor:
    """reward [H, ...], disc [H, ...], value [H + 1, ...] -> lambda-returns [H, ...]."""
    h = reward.shape[0]
    if disc.shape != reward.shape or value.shape[0] != h + 1 or value.shape[1:] != reward.shape[1:]:
        raise ValueError(f"lambda_returns: reward {tuple(reward.shape)} and disc {tuple(disc.shape)} must match, value "
                         f"{tuple(value.shape)} must have one more step")
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lambda_returns: lambda must be in [0, 1], got {lam}")
    interm = reward + disc * value[1:] * (1.0 - lam)
    out = [value[-1]]
    for k in reversed(range(h)):
        out.append(interm[k] + disc[k] * lam * out[-1])
    return torch.stack(out[:0:-1])
