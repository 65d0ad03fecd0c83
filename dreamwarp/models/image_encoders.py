# SPDX-License-Identifier: MIT
"""Image encoders of the direct visual students (docs/student.md#direct-visual-students; DreamMimic Table I baselines).

Each maps the student camera's image [N, C, S, S] (C = 2: depth and segmentation, S = 32, values in [0, 1]) to an
embedding [N, D] that takes the place of the world model's features in the student's token fusion
(:class:`dreamwarp.models.direct_student.DirectStudentPolicy`). The paper names the encoders but not their
architectures; these are ours (docs/student.md#direct-visual-students):

* ``resnet18``: torchvision's ResNet-18, first conv C -> 64 with a 3x3 kernel, stride 1 and no max-pool (the
  CIFAR-style stem: the ImageNet 7x7 / 2 stem and pool would leave a 1x1 map after layer3 at 32x32), global average
  pool -> 512, no pretraining (``resnet_stem="imagenet"`` keeps torchvision's 7x7 / 2 stem and max-pool, 16x less
  compute: the tiny CPU preset's choice). Its BatchNorms are replaced by GroupNorm (``resnet_groups`` groups): a BatchNorm in
  train mode normalises by the batch, so the rollout's log-probs (one env step of N envs) and the update's (a
  minibatch) would be different functions of the weights and the PPO ratio would not be 1 on unchanged weights.
* ``cnn``: LeNet-style "Simple-CNN": conv5 -> 6, ReLU, pool 2, conv5 -> 16, ReLU, pool 2, FC -> 256 (ReLU).
* ``vit``: torchvision's VisionTransformer (ViT-Tiny-style: patch 4 on 32x32 -> 64 tokens + CLS, d 192, 6 layers,
  3 heads, MLP 768), its patch projection taking C channels, the CLS token's final embedding -> 192 (no head).

Dropout inside the encoders is 0, so every forward is a deterministic function of the weights (the PPO ratio).

torchvision's wheel on PyPI is built against CUDA torch; with the CPU torch of the development machines its C++
ops (nms, roi_align, ...) do not load, and torchvision 0.28's import then fails registering a fake kernel of
``torchvision::nms``. :func:`import_torchvision` defines the two op schemas that import needs when the ops are
missing (only the models are used here, never the ops) and imports it again.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import torch
from torch import nn

ENCODERS = ("resnet18", "cnn", "vit")
RESNET_STEMS = ("cifar", "imagenet")
FEATURES = ("wm", *ENCODERS)  # StudentRunConfig.features: the world model or a direct image encoder

_OPS_STUB: Any = None  # the torch.library fragment defining the missing op schemas (kept alive)


def import_torchvision() -> ModuleType:
    """``import torchvision``, also where its C++ ops cannot load (see the module docstring)."""
    global _OPS_STUB
    try:
        import torchvision
    except RuntimeError as e:
        if "torchvision::nms" not in str(e):
            raise
        for name in [k for k in sys.modules if k == "torchvision" or k.startswith("torchvision.")]:
            del sys.modules[name]
        if _OPS_STUB is None:
            _OPS_STUB = torch.library.Library("torchvision", "FRAGMENT")
            _OPS_STUB.define("nms(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
            _OPS_STUB.define("qnms(Tensor qdets, Tensor scores, float iou_threshold) -> Tensor")
        import torchvision
    return torchvision


@dataclass(frozen=True)
class ImageEncoderConfig:
    """Sizes of the direct students' image encoders (ours, docs/student.md#direct-visual-students; the kind is chosen by
    ``StudentRunConfig.features``)."""

    image_channels: int = 2  # G.5: depth + segmentation
    image_size: int = 32  # G.5: 32 x 32
    resnet_groups: int = 8  # ours: GroupNorm groups in place of BatchNorm (module docstring)
    resnet_stem: str = "cifar"  # ours, adapted to 32x32: 3x3 / 1, no pool; "imagenet": torchvision's 7x7 / 2 + pool
    cnn_channels: tuple[int, int] = (6, 16)  # LeNet conv5-6, conv5-16
    cnn_kernel: int = 5  # LeNet 5x5 convolutions
    cnn_out: int = 256  # LeNet-style FC -> 256
    vit_patch: int = 4  # patch 4 on 32x32 -> 64 tokens
    vit_dim: int = 192  # ViT-Tiny d 192
    vit_layers: int = 6  # ViT-Tiny-style depth (6)
    vit_heads: int = 3  # ViT-Tiny heads
    vit_mlp: int = 768  # ViT-Tiny MLP 4 x 192

    def __post_init__(self) -> None:
        for name in ("image_channels", "image_size", "resnet_groups", "cnn_kernel", "cnn_out", "vit_patch", "vit_dim",
                     "vit_layers", "vit_heads", "vit_mlp"):
            if getattr(self, name) < 1:
                raise ValueError(f"ImageEncoderConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.image_size % self.vit_patch:
            raise ValueError(f"ImageEncoderConfig: image_size {self.image_size} is not a multiple of vit_patch "
                             f"{self.vit_patch}")
        if self.vit_dim % self.vit_heads:
            raise ValueError(f"ImageEncoderConfig: vit_dim {self.vit_dim} is not a multiple of vit_heads {self.vit_heads}")
        if self.resnet_stem not in RESNET_STEMS:
            raise ValueError(f"ImageEncoderConfig.resnet_stem must be one of {RESNET_STEMS}, got {self.resnet_stem!r}")
        if 64 % self.resnet_groups:
            raise ValueError(f"ImageEncoderConfig.resnet_groups {self.resnet_groups} must divide 64 (ResNet widths)")
        if (self.image_size - self.cnn_kernel + 1) // 2 - self.cnn_kernel + 1 < 2:
            raise ValueError(f"ImageEncoderConfig: a {self.image_size} image is too small for cnn_kernel {self.cnn_kernel}")

    def out_dim(self, kind: str) -> int:
        """Embedding width D of encoder ``kind``."""
        check_kind(kind)
        return {"resnet18": 512, "cnn": self.cnn_out, "vit": self.vit_dim}[kind]

    def replace(self, **changes: Any) -> ImageEncoderConfig:
        return dataclasses.replace(self, **changes)


def check_kind(kind: str) -> None:
    if kind not in ENCODERS:
        raise ValueError(f"unknown image encoder {kind!r}; choose one of {', '.join(ENCODERS)}")


class SimpleCNN(nn.Module):
    """LeNet-style encoder: [N, C, S, S] -> [N, cnn_out]."""

    def __init__(self, cfg: ImageEncoderConfig) -> None:
        super().__init__()
        c1, c2 = cfg.cnn_channels
        k = cfg.cnn_kernel
        side = ((cfg.image_size - k + 1) // 2 - k + 1) // 2
        self.net = nn.Sequential(nn.Conv2d(cfg.image_channels, c1, k), nn.ReLU(), nn.MaxPool2d(2),
                                 nn.Conv2d(c1, c2, k), nn.ReLU(), nn.MaxPool2d(2), nn.Flatten(),
                                 nn.Linear(c2 * side * side, cfg.cnn_out), nn.ReLU())

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)


class ResNet18Encoder(nn.Module):
    """torchvision ResNet-18 with the CIFAR-style stem and GroupNorm: [N, C, S, S] -> [N, 512]."""

    def __init__(self, cfg: ImageEncoderConfig) -> None:
        super().__init__()
        tv = import_torchvision()
        groups = cfg.resnet_groups
        net = tv.models.resnet18(weights=None, norm_layer=lambda ch: nn.GroupNorm(groups, ch))
        if cfg.resnet_stem == "cifar":
            net.conv1 = nn.Conv2d(cfg.image_channels, 64, kernel_size=3, stride=1, padding=1, bias=False)
            net.maxpool = nn.Identity()
        else:
            net.conv1 = nn.Conv2d(cfg.image_channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
        nn.init.kaiming_normal_(net.conv1.weight, mode="fan_out", nonlinearity="relu")  # torchvision's init
        net.fc = nn.Identity()
        self.net = net

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)


class ViTEncoder(nn.Module):
    """torchvision VisionTransformer with a C-channel patch projection: [N, C, S, S] -> CLS embedding [N, vit_dim]."""

    def __init__(self, cfg: ImageEncoderConfig) -> None:
        super().__init__()
        tv = import_torchvision()
        vt = tv.models.vision_transformer
        net = vt.VisionTransformer(image_size=cfg.image_size, patch_size=cfg.vit_patch, num_layers=cfg.vit_layers,
                                   num_heads=cfg.vit_heads, hidden_dim=cfg.vit_dim, mlp_dim=cfg.vit_mlp, dropout=0.0,
                                   attention_dropout=0.0)
        old = net.conv_proj
        net.conv_proj = nn.Conv2d(cfg.image_channels, cfg.vit_dim, kernel_size=cfg.vit_patch, stride=cfg.vit_patch)
        nn.init.trunc_normal_(net.conv_proj.weight, std=(1.0 / (cfg.image_channels * cfg.vit_patch**2)) ** 0.5)
        nn.init.zeros_(net.conv_proj.bias)
        del old
        net.heads = nn.Identity()
        self.net = net

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)


def build_encoder(kind: str, cfg: ImageEncoderConfig = ImageEncoderConfig()) -> nn.Module:
    """The encoder ``kind`` (``resnet18``, ``cnn`` or ``vit``) of ``cfg``'s sizes."""
    check_kind(kind)
    return {"resnet18": ResNet18Encoder, "cnn": SimpleCNN, "vit": ViTEncoder}[kind](cfg)
