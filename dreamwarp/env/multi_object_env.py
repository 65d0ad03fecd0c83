# SPDX-License-Identifier: MIT
"""Several HoiEnvs (one per object type) as one vectorised environment.

All worlds of one MuJoCo-Warp model share their shapes, so each object type gets its own HoiEnv
(its own Newton model); this wrapper concatenates them along the env axis in the given order:
rows ``[0, n_0)`` are object 0, ``[n_0, n_0 + n_1)`` object 1, ... Every observation dict also holds
``specialist`` [N] long, the object index of each row, which the distillation learner uses to pick
each env's specialist teacher (docs/training.md#generalist-distillation).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from dreamwarp.env.hoi_env import HoiEnv


def _cat(parts: Sequence[Any]) -> Any:
    """Concatenate tensors (dim 0) or, recursively, dicts of them."""
    first = parts[0]
    if isinstance(first, torch.Tensor):
        return torch.cat(list(parts), dim=0)
    if isinstance(first, dict):
        return {k: _cat([p[k] for p in parts]) for k in first}
    raise TypeError(f"cannot concatenate {type(first).__name__}")


class MultiObjectEnv:
    """HoiEnvs of different objects behind the HoiEnv step/reset interface (see the module docstring)."""

    def __init__(self, envs: Sequence[HoiEnv]) -> None:
        if not envs:
            raise ValueError("MultiObjectEnv needs at least one HoiEnv")
        devices = {str(e.device) for e in envs}
        if len(devices) != 1:
            raise ValueError(f"all envs must share one device, got {sorted(devices)}")
        self.envs = list(envs)
        actions = {e.num_actions for e in self.envs}
        if len(actions) != 1:
            raise ValueError(f"all envs must have one action size (one robot), got {sorted(actions)}")
        self.num_actions = actions.pop()
        self.device = self.envs[0].device
        self.sizes = [e.num_envs for e in self.envs]
        self.num_envs = sum(self.sizes)
        self.object_names = [e.object_name for e in self.envs]
        self.specialist = torch.cat(
            [torch.full((n,), i, dtype=torch.long, device=self.device) for i, n in enumerate(self.sizes)]
        )

    def _with_index(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {**obs, "specialist": self.specialist}

    def reset(self) -> dict[str, torch.Tensor]:
        return self._with_index(_cat([e.reset() for e in self.envs]))

    def step(self, actions: torch.Tensor, *, psi_eligible: torch.Tensor | None = None
             ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Step every HoiEnv on its rows of ``actions`` [N, A] (and of ``psi_eligible`` [N] bool, see HoiEnv.step)."""
        if tuple(actions.shape) != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must be [{self.num_envs}, {self.num_actions}], got {list(actions.shape)}")
        masks = [None] * len(self.envs) if psi_eligible is None else torch.split(psi_eligible, self.sizes)
        outs = [e.step(a, psi_eligible=m) for e, a, m in zip(self.envs, torch.split(actions, self.sizes), masks)]
        obs, reward, term, trunc = (_cat([o[i] for o in outs]) for i in range(4))
        infos = [o[4] for o in outs]
        info = {k: _cat([i[k] for i in infos]) for k in infos[0]}
        info["final_obs"] = self._with_index(info["final_obs"])
        return self._with_index(obs), reward, term, trunc, info

    def state_dict(self) -> dict[str, Any]:
        return {"envs": [e.state_dict() for e in self.envs], "objects": self.object_names}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["objects"] != self.object_names:
            raise ValueError(f"checkpoint envs are {state['objects']}, this MultiObjectEnv has {self.object_names}")
        for e, s in zip(self.envs, state["envs"]):
            e.load_state_dict(s)
