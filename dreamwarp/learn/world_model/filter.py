# SPDX-License-Identifier: MIT
"""Frozen-feature API: posterior filtering of N envs step by step, producing the student's phi_t (G.3, E.2).

Every control step: ``phi = filt.step(prop, image, prev_action, is_first)``. Rows with is_first restart from the
learned initial state (DreamMimic zeroes the latent instead; here it matches how the model was trained). No
gradient reaches the world model and no call syncs with the host. ``filt.latent`` is the current posterior
z_t = (h_t, s_t), to be stored per rollout step for multi-step latent distillation.
"""

from __future__ import annotations

import torch

from dreamwarp.models.rssm import RSSMState
from dreamwarp.models.world_model import WorldModel


class WorldModelFilter:
    """Holds the per-env latent of ``num_envs`` envs on the model's device.

    Args:
        model: the world model (it may keep training elsewhere; the filter only reads it).
        num_envs: N.
        sample: draw the posterior (G.3 default) or take its mode; None = ``cfg.replay.filter_sample``.
    """

    def __init__(self, model: WorldModel, num_envs: int, sample: bool | None = None) -> None:
        self.model = model
        self.num_envs = num_envs
        self.sample = model.cfg.replay.filter_sample if sample is None else sample
        with torch.no_grad():
            self.state = model.rssm.initial(num_envs).map(lambda x: x.clone())
        self.predictions: dict[str, torch.Tensor] = {}

    @property
    def feature_dim(self) -> int:
        return self.model.feature_dim

    @property
    def latent(self) -> RSSMState:
        """The current posterior state [N] (detached)."""
        return self.state

    @torch.no_grad()
    def step(self, prop: torch.Tensor, image: torch.Tensor | None, prev_action: torch.Tensor,
             is_first: torch.Tensor) -> torch.Tensor:
        """One filtering step -> phi_t [N, feature_dim] (detached).

        Args: prop [N, P], image [N, C, H, W] (uint8 or float in [0, 1]; None without images), prev_action [N, A]
        (the action executed before this observation; replaced by 0 where is_first), is_first [N] bool.
        """
        n = self.num_envs
        if prop.shape[0] != n or prev_action.shape[0] != n or is_first.shape != (n,):
            raise ValueError(f"WorldModelFilter.step: expected {n} envs, got prop {tuple(prop.shape)}, prev_action "
                             f"{tuple(prev_action.shape)}, is_first {tuple(is_first.shape)}")
        if is_first.dtype != torch.bool:
            raise ValueError(f"WorldModelFilter.step: is_first must be bool, got {is_first.dtype}")
        m = self.model
        # an episode's first step has no previous action: 0, as the replay records it (the transition zeroes it
        # too; this also keeps the last episode's action out of an encoder that reads it, encoder.prev_action_input)
        prev_action = torch.where(is_first[:, None], torch.zeros_like(prev_action), prev_action)
        embed = m.embed(prop, image, prev_action)
        self.state, _ = m.rssm.obs_step(self.state, prev_action, embed, is_first, self.sample)
        head_out = m.heads(m.rssm.features(self.state))
        self.predictions = m.heads.predictions(head_out, "raw")
        return m.features(self.state, head_out)
