# SPDX-License-Identifier: MIT
"""Discrete latents of the RSSM: unimix categoricals, straight-through samples and modes, KL with free bits; symlog.

Shapes: ``[..., S, C]`` = leading dims x categoricals x classes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def symlog(x: torch.Tensor) -> torch.Tensor:
    """sign(x) log(1 + |x|) (DreamerV3)."""
    return torch.sign(x) * torch.log1p(torch.abs(x))


def symexp(x: torch.Tensor) -> torch.Tensor:
    """Inverse of symlog: sign(x) (exp|x| - 1)."""
    return torch.sign(x) * torch.expm1(torch.abs(x))


def unimix_probs(logits: torch.Tensor, unimix: float) -> torch.Tensor:
    """(1 - u) softmax(logits) + u / C over the last dim (DreamerV3 unimix)."""
    probs = torch.softmax(logits.float(), dim=-1)
    if unimix > 0.0:
        probs = probs * (1.0 - unimix) + unimix / probs.shape[-1]
    return probs


def straight_through(onehot: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
    """Forward value ``onehot``, gradient of ``probs`` (onehot + probs - sg(probs), DreamerV3 v2 / NM512 sample)."""
    return onehot.detach() + probs - probs.detach()


def sample_onehot(probs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """A straight-through one-hot sample of each categorical in ``probs`` [..., S, C] (Gumbel-max, exact)."""
    u = torch.rand_like(probs) if generator is None else torch.rand(probs.shape, dtype=probs.dtype, device=probs.device,
                                                                  generator=generator)
    gumbel = -torch.log((-torch.log(u.clamp_min(1e-20))).clamp_min(1e-20))
    idx = torch.argmax(torch.log(probs.detach()) + gumbel, dim=-1)
    return straight_through(F.one_hot(idx, probs.shape[-1]).to(probs.dtype), probs)


def mode_onehot(probs: torch.Tensor) -> torch.Tensor:
    """The straight-through one-hot mode (argmax) of each categorical; its gradient is that of ``probs``.

    NM512 passes the gradient of the logits instead; the probability version is used for both sample and mode here.
    """
    idx = torch.argmax(probs.detach(), dim=-1)
    return straight_through(F.one_hot(idx, probs.shape[-1]).to(probs.dtype), probs)


def categorical_kl(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of independent categoricals [..., S, C], summed over S and C -> [...]."""
    return (p * (torch.log(p) - torch.log(q))).sum(dim=(-2, -1))


def kl_balance(post_probs: torch.Tensor, prior_probs: torch.Tensor, free_nats: float, dyn_scale: float,
               rep_scale: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """DreamerV3 KL loss: dyn = KL(sg(post) || prior), rep = KL(post || sg(prior)), each floored at free_nats.

    Args: probs [T, B, S, C] (unimixed). Returns (scalar loss, terms) with terms ``kl`` (the raw KL mean),
    ``kl_dyn`` and ``kl_rep`` (means of the floored values). The floor is applied per sample to the KL summed
    over all latents (as NM512 ``clip(min=free)``); below it the gradient is zero, as intended.
    """
    dyn = categorical_kl(post_probs.detach(), prior_probs)
    rep = categorical_kl(post_probs, prior_probs.detach())
    dyn_f = torch.clamp(dyn, min=free_nats).mean()
    rep_f = torch.clamp(rep, min=free_nats).mean()
    loss = dyn_scale * dyn_f + rep_scale * rep_f
    return loss, {"kl": dyn.detach().mean(), "kl_dyn": dyn_f.detach(), "kl_rep": rep_f.detach()}
