# SPDX-License-Identifier: MIT
"""Observation encoder E(o_t): a conv net for [depth, object mask] images and a symlog MLP for proprio (G.2).

Images are channels-first [..., C, H, W]: uint8 (0..255, divided by 255) or float in [0, 1]; the conv net sees
``image - 0.5`` of the channels ``encoder.channels`` selects (all by default; the visual-modality ablation). At DreamMimic's sizes: 32x32x2 -> 16 -> 32 -> 64 channels (16, 8, 4 px) -> 1024, proprio
MLP 3 x 256 -> 256, embed 1280.
"""

from __future__ import annotations

import torch
from torch import nn

from dreamwarp.models.distributions import symlog
from dreamwarp.models.wm_config import WorldModelConfig


def image_to_float(image: torch.Tensor) -> torch.Tensor:
    """uint8 images -> float32 / 255; float images -> float32 as they are (expected in [0, 1])."""
    if image.dtype == torch.uint8:
        return image.float() / 255.0
    if not image.is_floating_point():
        raise TypeError(f"image must be uint8 or floating point, got {image.dtype}")
    return image.float()


def select_channels(image: torch.Tensor, cfg: WorldModelConfig) -> torch.Tensor:
    """The channels the world model uses (``encoder.channels``) of images [..., C, H, W] -> [..., C', H, W]; the
    image as it is when it uses all of them."""
    e = cfg.encoder
    if image.shape[-3] != e.image_channels:
        raise ValueError(f"images have {image.shape[-3]} channels, the world model's encoder.image_channels is "
                         f"{e.image_channels}")
    if e.channels is None:
        return image
    return image[..., list(e.channels), :, :]


class ChannelLayerNorm(nn.Module):
    """LayerNorm over the channel dim of [N, C, H, W] (NM512 ChLayerNorm)."""

    def __init__(self, channels: int, eps: float = 1e-3) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def mlp(n_in: int, units: int, layers: int, eps: float = 1e-3) -> nn.Sequential:
    """``layers`` x [Linear(no bias), LayerNorm, SiLU] (NM512 MLP); identity when layers == 0."""
    mods: list[nn.Module] = []
    for i in range(layers):
        mods += [nn.Linear(n_in if i == 0 else units, units, bias=False), nn.LayerNorm(units, eps=eps), nn.SiLU()]
    return nn.Sequential(*mods)


class ConvEncoder(nn.Module):
    """k4 s2 SAME convs (no bias) + channel LN + SiLU, channels depth * 2^i; [N, C, H, W] -> [N, out_dim]."""

    def __init__(self, in_channels: int, image_size: int, depth: int, stages: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        ch = in_channels
        for i in range(stages):
            out = depth * 2**i
            # kernel 4, stride 2 on an even size: SAME padding is 1 on each side (out = in / 2)
            layers += [nn.Conv2d(ch, out, kernel_size=4, stride=2, padding=1, bias=False), ChannelLayerNorm(out), nn.SiLU()]
            ch = out
        self.layers = nn.Sequential(*layers)
        self.out_channels = ch
        self.out_res = image_size // 2**stages
        self.out_dim = ch * self.out_res**2

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.layers(image - 0.5).flatten(1)


class ObservationEncoder(nn.Module):
    """E(o_t) -> embed [..., E] from prop [..., P] and image [..., C, H, W] (and a_{t-1} if configured)."""

    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        e = cfg.encoder
        self.cfg = cfg
        self.cnn = ConvEncoder(len(e.seen_channels), e.image_size, e.cnn_depth, cfg.image_stages) if e.use_image else None
        n_vec = cfg.prop_dim + (cfg.action_dim if e.prev_action_input else 0)
        self.mlp = mlp(n_vec, e.mlp_units, e.mlp_layers)
        self.mlp_dim = e.mlp_units if e.mlp_layers > 0 else n_vec
        self.out_dim = self.mlp_dim + (self.cnn.out_dim if self.cnn is not None else 0)

    def forward(self, prop: torch.Tensor, image: torch.Tensor | None = None,
                prev_action: torch.Tensor | None = None) -> torch.Tensor:
        lead = prop.shape[:-1]
        x = symlog(prop) if self.cfg.encoder.symlog_inputs else prop
        if self.cfg.encoder.prev_action_input:
            if prev_action is None:
                raise ValueError("encoder.prev_action_input is set but no prev_action was given")
            x = torch.cat([x, prev_action], dim=-1)
        parts = [self.mlp(x)]
        if self.cnn is not None:
            if image is None:
                raise ValueError("the world model is configured with images (encoder.use_image) but none were given")
            img = select_channels(image_to_float(image), self.cfg)
            parts.insert(0, self.cnn(img.reshape(-1, *img.shape[-3:])).reshape(*lead, self.cnn.out_dim))
        return torch.cat(parts, dim=-1)
