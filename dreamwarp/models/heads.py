# SPDX-License-Identifier: MIT
"""Interaction-aware heads on feat = [stoch, deter] (G.2): reward, privileged, contact, 13-D object state.

Regression heads (reward 1, privileged 170, object state 13) predict targets normalised by a running
per-dimension mean / std (:class:`TargetNormalizer`); their loss is the squared error summed over dims in
normalised units (a unit-variance Gaussian NLL up to constants). The contact head is a Bernoulli logit (BCE).
Privileged target = [object state 13, IG 156, object contact 1] = 170 (DreamMimic's 164 truncation is not kept).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from dreamwarp.models.encoder import mlp
from dreamwarp.models.normalization import TargetNormalizer
from dreamwarp.models.wm_config import WorldModelConfig

REGRESSION_HEADS = ("reward", "privileged", "obj_state")
HEAD_ORDER = ("reward", "privileged", "contact", "obj_state")  # order inside phi (DreamMimic paper: r, x_priv, c, x_obj; docs/world_model.md#student-feature)


def head_targets(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Raw head targets from a batch of step fields [...]: reward [..., 1], privileged [..., 170],
    contact [...] in {0, 1}, obj_state [..., 13]."""
    contact = batch["obj_contact"].float()
    return {
        "reward": batch["reward"].float().unsqueeze(-1),
        "privileged": torch.cat([batch["obj_state"].float(), batch["ig"].float(), contact.unsqueeze(-1)], dim=-1),
        "contact": contact,
        "obj_state": batch["obj_state"].float(),
    }


class _Head(nn.Module):
    def __init__(self, feat_dim: int, units: int, layers: int, out_dim: int) -> None:
        super().__init__()
        self.body = mlp(feat_dim, units, layers)
        self.out = nn.Linear(units if layers else feat_dim, out_dim)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(feat))


class Heads(nn.Module):
    """The enabled heads (HeadsConfig flags) and the target normalisers of the regression heads."""

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        h = cfg.heads
        self.cfg = cfg
        dims = {"reward": 1, "privileged": h.privileged_dim, "contact": 1, "obj_state": h.obj_state_dim}
        layers = {"reward": h.reward_layers, "privileged": h.privileged_layers, "contact": h.contact_layers,
                  "obj_state": h.obj_state_layers}
        self.names = tuple(n for n in HEAD_ORDER if getattr(h, n))
        self.dims = {n: dims[n] for n in self.names}
        self.nets = nn.ModuleDict({n: _Head(cfg.feat_dim, h.units, layers[n], dims[n]) for n in self.names})
        self.norms = nn.ModuleDict({n: TargetNormalizer(dims[n], h.norm_min_std, h.norm_max_count)
                                    for n in self.names if n in REGRESSION_HEADS})

    @property
    def out_dim(self) -> int:
        """Width of the head block of phi (sum of enabled head dims)."""
        return sum(self.dims.values())

    def update_normalizers(self, targets: dict[str, torch.Tensor]) -> None:
        for n, norm in self.norms.items():
            norm.update(targets[n])

    def forward(self, feat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw network outputs [..., dim]: normalised predictions for regression heads, a logit for contact."""
        return {n: net(feat) for n, net in self.nets.items()}

    def losses(self, out: dict[str, torch.Tensor], targets: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Per-sample losses [...] of every enabled head."""
        res: dict[str, torch.Tensor] = {}
        for n in self.names:
            if n == "contact":
                res[n] = F.binary_cross_entropy_with_logits(out[n].squeeze(-1), targets[n], reduction="none")
            else:
                res[n] = (out[n] - self.norms[n].normalize(targets[n])).square().sum(-1)
        return res

    def predictions(self, out: dict[str, torch.Tensor], space: str = "raw") -> dict[str, torch.Tensor]:
        """Head outputs as predictions: regression heads in target units (``raw``) or normalised units
        (``normalized``); contact as a probability [..., 1]."""
        res: dict[str, torch.Tensor] = {}
        for n in self.names:
            if n == "contact":
                res[n] = torch.sigmoid(out[n])
            else:
                res[n] = self.norms[n].denormalize(out[n]) if space == "raw" else out[n]
        return res
