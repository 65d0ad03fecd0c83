# SPDX-License-Identifier: MIT
"""The direct students' feature source (docs/student.md#direct-visual-students): the camera image itself, in the place of
:class:`~dreamwarp.learn.world_model.online.OnlineWorldModel` inside
:class:`~dreamwarp.learn.algorithms.student_distillation.StudentDistillation`.

phi_t is the ``image`` group [N, C, H, W] flattened to [N, C H W] (the policy's encoder embeds it, with gradient);
there is no filter state, replay or world-model training. It keeps the episode bookkeeping the algorithm stores
(``is_first``, the executed ``prev_action``) with the same calls as the world model's loop, so the algorithm's
rollout code is one for both feature sources.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from dreamwarp.learn.world_model.online import OnlineWMConfig, _group


class ImageFeatures:
    """phi = the flattened image of an observation (see the module docstring); ``cfg`` names the groups."""

    trainer = None  # no world model to train (StudentDistillation.seed reads it)

    def __init__(self, cfg: OnlineWMConfig, num_envs: int, action_dim: int, device: str | torch.device = "cpu") -> None:
        self.cfg, self.num_envs, self.device = cfg, num_envs, torch.device(device)
        self.prev_action = torch.zeros(num_envs, action_dim, device=self.device)  # a_{t-1} executed (clamped)
        self.is_first = torch.ones(num_envs, dtype=torch.bool, device=self.device)  # o_t starts an episode

    def _phi(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        image = _group(obs, self.cfg.image_group, "ImageFeatures")
        if image.dim() != 4:
            raise ValueError(f"ImageFeatures: the {self.cfg.image_group!r} group has shape {tuple(image.shape)}, "
                             "expected [N, C, H, W]")
        return image.flatten(1).to(torch.float32)

    def observe(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """phi_t [N, C H W] of o_t (commits nothing: there is no filter state)."""
        return self._phi(obs)

    def peek(self, obs: Mapping[str, torch.Tensor], prev_action: torch.Tensor, is_first: torch.Tensor) -> torch.Tensor:
        """phi of another observation (terminal, last of the rollout) [N, C H W]."""
        return self._phi(obs)

    def executed(self, actions: torch.Tensor) -> torch.Tensor:
        """The executed (clamped) actions [N, A], as the env applies them."""
        return actions.clamp(-self.cfg.action_clip, self.cfg.action_clip)

    def arrive(self, actions: torch.Tensor, reward: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
               final_obs: Mapping[str, torch.Tensor] | None = None) -> None:
        """After env.step: a_t becomes a_{t-1}; ended envs start an episode at the next observation."""
        self.prev_action = self.executed(actions)
        self.is_first = terminated | truncated

    def reset_episodes(self) -> None:
        self.is_first = torch.ones_like(self.is_first)

    def update(self) -> dict[str, torch.Tensor]:
        return {}  # nothing to train

    def state_dict(self) -> dict[str, Any]:
        return {"prev_action": self.prev_action.clone(), "is_first": self.is_first.clone()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.prev_action = state["prev_action"].to(self.device).clone()
        self.is_first = state["is_first"].to(self.device).clone()
