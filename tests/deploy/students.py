# SPDX-License-Identifier: MIT
"""Student run folders for the deploy tests, made without training: a resolved tiny student config (the tiny preset's
networks, the default SMPL-X box task), weights from a seed, normaliser statistics set to non-trivial values, saved as a
train-student run's ``config.json`` + ``model_000001.pt`` (what ``load_student`` reads)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from dreamwarp.config_io import config_to_dict
from dreamwarp.learn.runners.checkpoint import save_checkpoint, save_config
from dreamwarp.learn.runners.student import StudentRunConfig, build_policy, resolve_config
from dreamwarp.learn.runners.teacher import TeacherRunConfig
from dreamwarp.models.world_model import WorldModel

DEPLOY_EXTRA = 'needs the deploy extra (onnx, onnxruntime): pip install -e ".[deploy]"'


def _stats(module: torch.nn.Module, g: torch.Generator) -> None:
    """Random running statistics (mean ~ N(0, 1), var in [0.25, 4]) in every normaliser of ``module``."""
    for name, buf in module.named_buffers():
        if name.endswith(".mean") or name == "mean":
            buf.copy_(torch.randn(buf.shape, generator=g, dtype=buf.dtype))
        elif name.endswith(".var") or name == "var":
            buf.copy_(0.25 + 3.75 * torch.rand(buf.shape, generator=g, dtype=buf.dtype))


def student_config(features: str = "wm", teacher: str = "teacher.pt", robot: str = "smplx", assets: str | None = None,
                   **overrides) -> StudentRunConfig:
    """The resolved tiny student run config of the box task (``features``: wm, resnet18, cnn, vit) for ``robot``
    (its asset in ``assets``); ``goal_mode`` (an override): the policy's StudentPolicyConfig.goal_mode."""
    goal_mode = overrides.pop("goal_mode", "full")
    cfg = StudentRunConfig.from_preset("tiny", teachers=[teacher], features=features, num_envs=2, **overrides)
    cfg = dataclasses.replace(cfg, policy=cfg.policy.replace(goal_mode=goal_mode))
    return resolve_config(cfg, [TeacherRunConfig(object_name="box", robot=robot, assets=assets)])


@torch.no_grad()
def make_student_run(folder: Path, features: str = "wm", seed: int = 0, **overrides) -> Path:
    """A student run folder with an untrained (seeded) policy and world model; returns its checkpoint."""
    cfg = student_config(features, **overrides)
    torch.manual_seed(seed)
    policy = build_policy(cfg)
    model = WorldModel(cfg.wm_config) if cfg.wm_config is not None else None
    g = torch.Generator().manual_seed(seed + 1)
    for m in (policy, model):
        if m is not None:
            _stats(m, g)
    if model is not None:
        model.rssm.init_deter.normal_(0.0, 0.5, generator=g)  # a non-zero learned initial state
    save_config(folder, dataclasses.replace(cfg))
    state = {"algorithm": {"policy": policy.state_dict(),
                           "student": {"wm": {"model": model.state_dict() if model is not None else None}}},
             "config": config_to_dict(cfg)}
    return save_checkpoint(folder / "model_000001.pt", state)


@torch.no_grad()
def make_teacher_run(folder: Path, seed: int = 0) -> Path:
    """A teacher run folder (tiny preset network, box task) with seeded weights and random normaliser statistics."""
    from dreamwarp.learn.runners.teacher import make_policy

    cfg = TeacherRunConfig.from_preset("tiny", object_name="box", num_envs=2)
    torch.manual_seed(seed)
    policy = make_policy(cfg)
    _stats(policy, torch.Generator().manual_seed(seed + 1))
    save_config(folder, cfg)
    return save_checkpoint(folder / "model_000001.pt", {"algorithm": {"policy": policy.state_dict()},
                                                        "config": config_to_dict(cfg)})
