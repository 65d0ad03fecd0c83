# SPDX-License-Identifier: MIT
"""Multi-step latent distillation (docs/world_model.md#latent-distillation): compare prior rollouts of the frozen RSSM under the
student's and the teacher's mean action.

    L_lat = coef * (1/H) * sum_h [ MSE(h_S,h, h_T,h) + lambda_stoch * MSE(s_S,h, s_T,h) ]

Both rollouts start at the stored posterior latent z_t = (h_t, s_t), reuse the SAME action at every step and
take the prior mode (no sampling). Gradients reach only the student action: the RSSM's parameters are taken
out of the graph, and the teacher rollout runs without gradient.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from dreamwarp.models.rssm import RSSM, PriorRollout, RSSMState


@dataclass
class LatentDistillConfig:
    coef: float = 0.1  # G.4 multistep latent distill coef
    horizon: int = 3  # G.4 H
    lambda_stoch: float = 0.1  # G.4 lambda_stoch


@contextlib.contextmanager
def parameters_frozen(module: nn.Module) -> Iterator[None]:
    """Within the block, ops on ``module``'s parameters record no gradient for them (restored afterwards)."""
    params = [p for p in module.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def rollout_distance(student: PriorRollout, teacher: PriorRollout, lambda_stoch: float) -> torch.Tensor:
    """(1/H) sum_h [MSE(deter) + lambda_stoch MSE(one-hot stoch)] (scalar)."""
    H = student.deter.shape[0]
    total = student.deter.new_zeros(())
    for h in range(H):
        total = total + F.mse_loss(student.deter[h], teacher.deter[h])
        total = total + lambda_stoch * F.mse_loss(student.stoch[h].flatten(-2), teacher.stoch[h].flatten(-2))
    return total / H


def latent_distillation_loss(rssm: RSSM, start: RSSMState, student_action: torch.Tensor, teacher_action: torch.Tensor,
                             cfg: LatentDistillConfig | None = None) -> torch.Tensor:
    """L_lat for a batch: start latent [B] (posterior, detached here), actions [B, A] -> scalar loss.

    Differentiable w.r.t. ``student_action`` only.
    """
    cfg = cfg or LatentDistillConfig()
    if student_action.shape != teacher_action.shape:
        raise ValueError(f"latent_distillation_loss: student action {tuple(student_action.shape)} != teacher "
                         f"action {tuple(teacher_action.shape)}")
    start = start.detach()
    with parameters_frozen(rssm):
        s_roll = rssm.imagine_repeated(start, student_action, cfg.horizon)
        with torch.no_grad():
            t_roll = rssm.imagine_repeated(start, teacher_action.detach(), cfg.horizon)
    return cfg.coef * rollout_distance(s_roll, t_roll, cfg.lambda_stoch)
