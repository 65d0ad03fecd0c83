# SPDX-License-Identifier: MIT
"""RecH: reconstruction decoder (G.2). Its outputs only train the world model; they never reach a policy.

Image: Linear(feat -> 4x4xC_last) -> ConvTranspose k4 s2 mirroring the encoder -> [C, H, W] + 0.5, loss MSE
summed over pixels. Proprio: MLP -> symlog(prop), loss squared error summed over dims (symlog-MSE).
"""

from __future__ import annotations

import torch
from torch import nn

from dreamwarp.models.distributions import symexp, symlog
from dreamwarp.models.encoder import (
    ChannelLayerNorm,
    image_to_float,
    mlp,
    select_channels,
)
from dreamwarp.models.wm_config import WorldModelConfig


class ConvDecoder(nn.Module):
    """feat [N, F] -> image mean [N, C, H, W]; channels depth * 2^(stages-1) ... depth -> C."""

    def __init__(self, feat_dim: int, out_channels: int, image_size: int, depth: int, stages: int) -> None:
        super().__init__()
        self.res0 = image_size // 2**stages
        self.ch0 = depth * 2 ** (stages - 1)
        self.linear = nn.Linear(feat_dim, self.ch0 * self.res0**2)
        layers: list[nn.Module] = []
        ch = self.ch0
        for i in range(stages):
            last = i == stages - 1
            out = out_channels if last else ch // 2
            # kernel 4, stride 2, padding 1 exactly doubles the size
            layers.append(nn.ConvTranspose2d(ch, out, kernel_size=4, stride=2, padding=1, bias=last))
            if not last:
                layers += [ChannelLayerNorm(out), nn.SiLU()]
            ch = out
        self.layers = nn.Sequential(*layers)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        x = self.linear(feat).reshape(-1, self.ch0, self.res0, self.res0)
        return self.layers(x) + 0.5


class Decoder(nn.Module):
    """Reconstructs image and/or proprio from feat [..., F]."""

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        e, d = cfg.encoder, cfg.decoder
        self.image = (ConvDecoder(cfg.feat_dim, len(e.seen_channels), e.image_size, e.cnn_depth, cfg.image_stages)
                      if d.image and e.use_image else None)
        if d.prop:
            body = mlp(cfg.feat_dim, d.mlp_units, d.mlp_layers)
            self.prop = nn.Sequential(body, nn.Linear(d.mlp_units if d.mlp_layers else cfg.feat_dim, cfg.prop_dim))
        else:
            self.prop = None

    def predict_image(self, feat: torch.Tensor) -> torch.Tensor:
        """feat [..., F] -> image mean [..., C', H, W] in [0, 1] units (unbounded); C' = the channels the world model
        uses (``encoder.channels``)."""
        out = self.image(feat.reshape(-1, feat.shape[-1]))
        return out.reshape(*feat.shape[:-1], *out.shape[1:])

    def predict_prop(self, feat: torch.Tensor) -> torch.Tensor:
        """feat [..., F] -> proprio in its own units (symexp of the symlog-space output)."""
        return symexp(self.prop(feat))

    def losses(self, feat: torch.Tensor, prop: torch.Tensor, image: torch.Tensor | None) -> dict[str, torch.Tensor]:
        """Per-sample reconstruction losses [...]: ``image`` (MSE summed over pixels), ``prop`` (symlog-MSE summed)."""
        out: dict[str, torch.Tensor] = {}
        if self.image is not None and image is not None:
            target = select_channels(image_to_float(image), self.cfg)
            out["image"] = (self.predict_image(feat) - target).square().flatten(-3).sum(-1)
        if self.prop is not None:
            out["prop"] = (self.prop(feat) - symlog(prop)).square().sum(-1)
        return out
