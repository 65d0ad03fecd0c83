# SPDX-License-Identifier: MIT
"""Multi-step latent distillation loss: the G.4 formula, gradients to the student action only."""

from __future__ import annotations

import torch

from dreamwarp.models.latent_distillation import LatentDistillConfig, latent_distillation_loss
from dreamwarp.models.rssm import RSSM
from dreamwarp.models.wm_config import RSSMConfig


def setup():
    torch.manual_seed(0)
    rssm = RSSM(RSSMConfig(deter=16, hidden=12, stoch=3, classes=4), 5, 7)
    start = rssm.img_step(rssm.initial(6), torch.randn(6, 5), sample=False).detach()
    return rssm, start


def test_matches_the_formula_by_hand():
    rssm, start = setup()
    a_s, a_t = torch.randn(6, 5), torch.randn(6, 5)
    cfg = LatentDistillConfig(coef=0.1, horizon=3, lambda_stoch=0.1)
    loss = latent_distillation_loss(rssm, start, a_s, a_t, cfg)
    # independent: step the prior by hand with the same action, mode, no sampling
    total = 0.0
    zs, zt = start, start
    for _ in range(3):
        zs = rssm.img_step(zs, a_s, sample=False)
        zt = rssm.img_step(zt, a_t, sample=False)
        d = ((zs.deter - zt.deter) ** 2).mean()
        s = ((zs.stoch.flatten(-2) - zt.stoch.flatten(-2)) ** 2).mean()
        total = total + d + 0.1 * s
    assert torch.allclose(loss, 0.1 * total / 3, rtol=1e-5)
    assert float(latent_distillation_loss(rssm, start, a_t, a_t, cfg)) == 0.0


def test_gradient_reaches_only_the_student_action():
    rssm, start = setup()
    a_s = torch.randn(6, 5, requires_grad=True)
    a_t = torch.randn(6, 5, requires_grad=True)
    loss = latent_distillation_loss(rssm, start, a_s, a_t)
    loss.backward()
    assert a_s.grad is not None and float(a_s.grad.abs().max()) > 0
    assert a_t.grad is None
    assert all(p.grad is None for p in rssm.parameters())
    assert all(p.requires_grad for p in rssm.parameters())  # restored after the call
