# SPDX-License-Identifier: MIT
"""Multi-step latent distillation (docs/world_model.md#latent-distillation): compare prior rollouts of the frozen RSSM under the
student's and the teacher's mean action.

    L_lat = coef * (1/H) * sum_h [ MSE(h_S,h, h_T,h) + lambda_stoch * MSE(s_S,h, s_T,h) ]      form "mean"

(DreamMimic's code: MSE is the mean over the dimensions, coef 0.1), or the paper's Eq. (III-E) with squared norms
summed over dimensions and steps::

    L_lat = coef * sum_h [ ||h_S,h - h_T,h||^2 + lambda_stoch ||s_S,h - s_T,h||^2 ]                 form "sum"

Both forms average over the batch. At H 3, deter 128 and 32 x 8 latents the sum form is 3 x 128 = 384 times the
mean form's deterministic term (768 for the stochastic one) before the coefficients; :func:`gradient_ratio` measures
what that does to the student's gradient beside the action loss's (docs/training.md#the-student).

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


LATENT_FORMS = ("mean", "sum")


@dataclass
class LatentDistillConfig:
    coef: float = 0.1  # G.4 multistep latent distill coef (the paper's w_wm of the sum form is not given)
    horizon: int = 3  # G.4 H
    lambda_stoch: float = 0.1  # G.4 lambda_stoch
    form: str = "mean"  # "mean": DreamMimic's code (MSE over dimensions); "sum": the paper's Eq. III-E (squared norms)

    def __post_init__(self) -> None:
        if self.form not in LATENT_FORMS:
            raise ValueError(f"LatentDistillConfig.form must be one of {LATENT_FORMS}, got {self.form!r}")
        if self.horizon < 1 or self.coef < 0 or self.lambda_stoch < 0:
            raise ValueError(f"LatentDistillConfig: need horizon >= 1, coef >= 0, lambda_stoch >= 0, got "
                             f"{self.horizon}, {self.coef}, {self.lambda_stoch}")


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


def rollout_distance(student: PriorRollout, teacher: PriorRollout, lambda_stoch: float,
                     form: str = "mean") -> torch.Tensor:
    """(1/H) sum_h [MSE(deter) + lambda_stoch MSE(one-hot stoch)] ("mean"), or sum_h [||deter||^2 + lambda_stoch
    ||stoch||^2] averaged over the batch ("sum") (scalar)."""
    H = student.deter.shape[0]
    total = student.deter.new_zeros(())
    for h in range(H):
        ds, dt = student.deter[h], teacher.deter[h]
        ss, st = student.stoch[h].flatten(-2), teacher.stoch[h].flatten(-2)
        if form == "sum":
            total = total + ((ds - dt) ** 2).sum(-1).mean() + lambda_stoch * ((ss - st) ** 2).sum(-1).mean()
        else:
            total = total + F.mse_loss(ds, dt) + lambda_stoch * F.mse_loss(ss, st)
    return total if form == "sum" else total / H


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
    return cfg.coef * rollout_distance(s_roll, t_roll, cfg.lambda_stoch, cfg.form)


def gradient_ratio(rssm: RSSM, start: RSSMState, student_action: torch.Tensor, teacher_action: torch.Tensor,
                   cfg: LatentDistillConfig | None = None, action_coef: float = 1.0) -> float:
    """||d L_lat / d mu_S|| / ||d L_action / d mu_S|| over a batch (start [B], actions [B, A]): how much the latent
    distillation pulls on the student's mean action beside the action matching L_action = action_coef mean_B
    sum_A (mu_S - mu_T)^2 (the student loss's two supervised terms; docs/training.md#the-student)."""
    mu = student_action.detach().clone().requires_grad_(True)
    (g_lat,) = torch.autograd.grad(latent_distillation_loss(rssm, start, mu, teacher_action, cfg), mu)
    g_act = 2.0 * action_coef * (mu.detach() - teacher_action.detach()) / mu.shape[0]  # d/dmu of mean_B sum_A (.)^2
    return float(g_lat.norm() / g_act.norm().clamp_min(1e-30))
