# SPDX-License-Identifier: MIT
"""The DreamMimic world model: encoder + RSSM + RecH decoder + interaction-aware heads, and its loss.

    L_wm = dyn KL_dyn + rep KL_rep (free bits) + L_image + L_prop + L_rew + L_priv + L_con + L_obj

Every term is a mean over [T, B] and is logged. Batches are dicts of time-major fields [T, B, ...]
(:mod:`dreamwarp.models.wm_batch`). The student's feature is

    phi_t = [h_t (or s_t, ablation), r_hat, x_priv_hat, c_hat, x_obj_hat]   (detached)

with regression predictions in normalised target units by default (FeatureConfig.predictions) and c_hat a
probability.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from dreamwarp.models.decoder import Decoder
from dreamwarp.models.distributions import kl_balance
from dreamwarp.models.encoder import ObservationEncoder
from dreamwarp.models.heads import Heads, head_targets
from dreamwarp.models.rssm import RSSM, RSSMState
from dreamwarp.models.wm_config import WorldModelConfig


class WMLoss(NamedTuple):
    """Total loss (scalar, with graph), detached per-term means, and the posterior states [T, B]."""

    loss: torch.Tensor
    terms: dict[str, torch.Tensor]
    post: RSSMState


class WorldModel(nn.Module):
    def __init__(self, cfg: WorldModelConfig) -> None:
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.encoder = ObservationEncoder(cfg)
        self.rssm = RSSM(cfg.rssm, cfg.action_dim, self.encoder.out_dim)
        self.decoder = Decoder(cfg)
        self.heads = Heads(cfg)

    # ------------------------------------------------------------------------------------------- features
    @property
    def latent_feature_dim(self) -> int:
        return self.cfg.rssm.deter if self.cfg.feature.source == "deter" else self.cfg.stoch_flat

    @property
    def feature_dim(self) -> int:
        """Width of phi: 128 + 1 + 170 + 1 + 13 = 313 at the default sizes."""
        return self.latent_feature_dim + (self.heads.out_dim if self.cfg.feature.heads else 0)

    def feature_slices(self) -> dict[str, slice]:
        """Where each part sits in phi: ``latent`` (h or s) and each enabled head, in phi order."""
        out = {"latent": slice(0, self.latent_feature_dim)}
        i = self.latent_feature_dim
        if self.cfg.feature.heads:
            for n, d in self.heads.dims.items():
                out[n] = slice(i, i + d)
                i += d
        return out

    def features(self, state: RSSMState, head_out: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
        """phi [..., feature_dim] of a state [...] (heads are evaluated here unless their outputs are given)."""
        latent = state.deter if self.cfg.feature.source == "deter" else state.stoch.flatten(-2)
        if not self.cfg.feature.heads:
            return latent
        if head_out is None:
            head_out = self.heads(self.rssm.features(state))
        preds = self.heads.predictions(head_out, self.cfg.feature.predictions)
        return torch.cat([latent] + [preds[n] for n in self.heads.names], dim=-1)

    # ------------------------------------------------------------------------------------------ filtering
    def _action(self, prev_action: torch.Tensor) -> torch.Tensor:
        return prev_action if self.cfg.rssm.action_conditioning else torch.zeros_like(prev_action)

    def embed(self, prop: torch.Tensor, image: torch.Tensor | None, prev_action: torch.Tensor) -> torch.Tensor:
        """E(o_t) [..., E] (the previous action enters only when encoder.prev_action_input)."""
        return self.encoder(prop, image, self._action(prev_action))

    def observe(self, batch: dict[str, torch.Tensor], sample: bool = True,
                state: RSSMState | None = None) -> tuple[RSSMState, torch.Tensor]:
        """Posterior states [T, B] and prior probs [T, B, S, C] of a time-major batch."""
        emb = self.embed(batch["prop"], batch.get("image"), batch["prev_action"])
        return self.rssm.observe(emb, self._action(batch["prev_action"]), batch["is_first"], state, sample)

    @torch.no_grad()
    def update_normalizers(self, batch: dict[str, torch.Tensor]) -> None:
        """Fold a batch's head targets into the running target statistics (call before ``loss`` when training)."""
        self.heads.update_normalizers(head_targets(batch))

    def freeze_normalizers(self, frozen: bool = True) -> None:
        """Freeze (or unfreeze) the head-target normalisers: ``update_normalizers`` then leaves them as they are, so
        phi's normalised predictions keep their meaning while a student reads them (docs/student.md#frozen-head-normalisers)."""
        for norm in self.heads.norms.values():
            norm.freeze(frozen)

    @property
    def normalizers_frozen(self) -> bool:
        """True when every head-target normaliser is frozen (also when there are none)."""
        return all(norm.frozen for norm in self.heads.norms.values())

    # ----------------------------------------------------------------------------------------------- loss
    def loss(self, batch: dict[str, torch.Tensor]) -> WMLoss:
        """L_wm of a time-major batch [T, B]; terms: loss, kl, kl_dyn, kl_rep, image, prop, reward, privileged,
        contact, obj_state (those enabled) and obj_pos_err_cm (object-state head, world units)."""
        c = self.cfg.loss
        post, prior = self.observe(batch, sample=True)
        kl, terms = kl_balance(post.probs, prior, c.free_nats, c.dyn_scale, c.rep_scale)
        feat = self.rssm.features(post)
        parts = self.decoder.losses(feat, batch["prop"], batch.get("image"))
        targets = head_targets(batch)
        head_out = self.heads(feat)
        parts.update(self.heads.losses(head_out, targets))
        total = kl
        for name, value in parts.items():
            m = value.mean()
            total = total + getattr(c, name) * m
            terms[name] = m.detach()
        terms["loss"] = total.detach()
        if "obj_state" in head_out:
            with torch.no_grad():
                pos = self.heads.norms["obj_state"].denormalize(head_out["obj_state"])[..., :3]
                terms["obj_pos_err_cm"] = 100.0 * (pos - targets["obj_state"][..., :3]).norm(dim=-1).mean()
        return WMLoss(total, terms, post)
