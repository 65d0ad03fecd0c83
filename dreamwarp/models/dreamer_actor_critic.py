# SPDX-License-Identifier: MIT
"""The single-stage Dreamer baseline's networks on the RSSM feature feat = [stoch, deter] (docs/student.md#dreamer-baseline).

* :class:`GaussianActor` - DreamerV3 v1 ``actor_dist_cont: normal`` (``jaxutils`` MLP head ``normal``): an MLP to
  2A outputs (mean, std), pi(a | s) = Normal(tanh(mean), (maxstd - minstd) sigmoid(std + 2) + minstd) per action
  (minstd 0.1, maxstd 1.0), independent over the A = 153 actions. ``mode`` = tanh(mean) (evaluation).
* :class:`TwoHotCritic` - v(s) as a symlog two-hot distribution over 255 bins (v1 ``critic.dist: symlog_disc``,
  ``outscale 0``: the last layer starts at zero, so v = 0 everywhere at first).
* :class:`ContinueHead` - the world model's continuation flag (v1 ``cont`` head, Bernoulli on 1 - is_terminal;
  docs/student.md#dreamer-baseline: a continuation head on 1 - is_terminal), trained with the world model.

Sizes are :class:`DreamerNetConfig` (v1 uses 5 x 1024 for actor / critic at XL, 2 x 512 in the NM512 port; here the
DreamMimic world model's widths by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from dreamwarp.models.encoder import mlp
from dreamwarp.models.twohot import SymlogTwoHot


@dataclass(frozen=True)
class DreamerNetConfig:
    """Actor, critic and continuation-head sizes."""

    actor_layers: int = 2  # NM512 actor.layers (v1 small: 2 x 512)
    actor_units: int = 256  # ours: the DreamMimic world model's head width (G.1 units 256)
    critic_layers: int = 2  # NM512 critic.layers
    critic_units: int = 256  # ours (G.1 units)
    cont_layers: int = 2  # NM512 cont_head.layers
    cont_units: int = 256  # ours (G.1 units)
    min_std: float = 0.1  # v1 actor.minstd
    max_std: float = 1.0  # v1 actor.maxstd
    bins: int = 255  # v1 critic.bins
    bin_low: float = -20.0  # v1 symlog_disc range
    bin_high: float = 20.0
    critic_outscale: float = 0.0  # v1 critic.outscale: 0 = the last layer starts at zero

    def __post_init__(self) -> None:
        if not 0.0 < self.min_std < self.max_std:
            raise ValueError(f"DreamerNetConfig: needs 0 < min_std < max_std, got {self.min_std}, {self.max_std}")


class _MLPHead(nn.Module):
    def __init__(self, n_in: int, units: int, layers: int, n_out: int, outscale: float = 1.0) -> None:
        super().__init__()
        self.body = mlp(n_in, units, layers)
        self.out = nn.Linear(units if layers else n_in, n_out)
        if outscale == 0.0:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)
        elif outscale != 1.0:
            with torch.no_grad():
                self.out.weight.mul_(outscale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(x))


class GaussianAction:
    """Independent Normal(mean [..., A], std [..., A]) with log-prob and entropy summed over A."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean, self.std = mean, std

    def rsample(self) -> torch.Tensor:
        """A reparameterised sample [..., A] (differentiable in mean and std)."""
        return self.mean + self.std * torch.randn_like(self.mean)

    @property
    def mode(self) -> torch.Tensor:
        return self.mean

    def log_prob(self, a: torch.Tensor) -> torch.Tensor:
        z = (a - self.mean) / self.std
        return (-0.5 * z.square() - torch.log(self.std) - 0.5 * math.log(2 * math.pi)).sum(-1)

    def entropy(self) -> torch.Tensor:
        """sum_A 0.5 log(2 pi e std^2) [...]."""
        return (torch.log(self.std) + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)


class GaussianActor(nn.Module):
    """pi(a | feat): feat [..., F] -> :class:`GaussianAction` over A actions (see the module docstring)."""

    def __init__(self, feat_dim: int, action_dim: int, cfg: DreamerNetConfig = DreamerNetConfig()) -> None:
        super().__init__()
        self.cfg, self.action_dim = cfg, action_dim
        self.net = _MLPHead(feat_dim, cfg.actor_units, cfg.actor_layers, 2 * action_dim)

    def forward(self, feat: torch.Tensor) -> GaussianAction:
        mean, std = self.net(feat).chunk(2, dim=-1)
        c = self.cfg
        return GaussianAction(torch.tanh(mean), (c.max_std - c.min_std) * torch.sigmoid(std + 2.0) + c.min_std)

    def min_entropy(self) -> float:
        """Entropy of the narrowest policy (every std = min_std), for the logged randomness."""
        return self.action_dim * (math.log(self.cfg.min_std) + 0.5 * math.log(2 * math.pi * math.e))

    def max_entropy(self) -> float:
        return self.action_dim * (math.log(self.cfg.max_std) + 0.5 * math.log(2 * math.pi * math.e))


class TwoHotCritic(nn.Module):
    """v(feat): logits [..., K] over the symlog bins; ``value`` = their mean [...]."""

    def __init__(self, feat_dim: int, cfg: DreamerNetConfig = DreamerNetConfig()) -> None:
        super().__init__()
        self.dist = SymlogTwoHot(cfg.bins, cfg.bin_low, cfg.bin_high)
        self.net = _MLPHead(feat_dim, cfg.critic_units, cfg.critic_layers, cfg.bins, cfg.critic_outscale)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.net(feat)

    def value(self, feat: torch.Tensor) -> torch.Tensor:
        return self.dist.mean(self.net(feat))


class ContinueHead(nn.Module):
    """Bernoulli logit [...] of cont = 1 - is_terminal from feat [..., F]."""

    def __init__(self, feat_dim: int, cfg: DreamerNetConfig = DreamerNetConfig()) -> None:
        super().__init__()
        self.net = _MLPHead(feat_dim, cfg.cont_units, cfg.cont_layers, 1)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.net(feat).squeeze(-1)
