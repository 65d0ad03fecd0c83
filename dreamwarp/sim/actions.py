# SPDX-License-Identifier: MIT
"""Policy actions in [-1, 1] -> PD position targets of the 153 hinges (docs/task.md#actions).

target = offset + scale * clamp(a, -1, 1), per DoF in :data:`dreamwarp.assets.smplx.DOF_NAMES`
order. offset = (hi + lo) / 2 and scale = (hi - lo) / 2 from the joint ranges, then the reference's
two quirks (both on by default, :class:`dreamwarp.sim.config.ActionConfig`):

* every DoF with |offset| > 0.1 gets offset 0 and scale = scale[0] = pi (this hits the ten
  asymmetric fingertip x hinges, whose range is [-90, 5.625] or [-5.625, 90] degrees);
* L_Knee_z and R_Knee_z (DoF 5 and 17) get scale 5.

With the quirks the scale multiset is 71 x pi, 58 x 0.0982, 22 x 0.9708, 2 x 5 and every offset
is 0, so an action is an absolute joint-angle target normalised by the range (not an offset from
the reference). Targets beyond the joint limits are not clamped (as in the reference); the limit
constraint stops the joint.
"""

from __future__ import annotations

import torch

from dreamwarp.assets.smplx import NUM_DOFS, dof_limits
from dreamwarp.sim.config import ActionConfig


def pd_action_offset_scale(
    cfg: ActionConfig | None = None, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-DoF offset [153] and scale [153] of the PD action mapping (docs/task.md#actions)."""
    cfg = cfg or ActionConfig()
    lo, hi = dof_limits(torch.float64)
    offset = 0.5 * (hi + lo)
    scale = 0.5 * (hi - lo)
    if cfg.offset_quirk:
        big = offset.abs() > cfg.offset_quirk_threshold
        scale = torch.where(big, scale[0], scale)
        offset = torch.where(big, torch.zeros_like(offset), offset)
    if cfg.knee_quirk:
        for d in cfg.knee_dofs:
            if not 0 <= d < NUM_DOFS:
                raise ValueError(f"knee DoF index {d} outside 0..{NUM_DOFS - 1}")
            scale[d] = cfg.knee_scale
    return offset.to(device=device, dtype=dtype), scale.to(device=device, dtype=dtype)


def actions_to_targets(actions: torch.Tensor, offset: torch.Tensor, scale: torch.Tensor, clip: float = 1.0) -> torch.Tensor:
    """PD targets [N, 153] from actions [N, 153] (clamped to [-clip, clip])."""
    if actions.shape[-1] != NUM_DOFS:
        raise ValueError(f"actions must have {NUM_DOFS} columns (one per hinge), got shape {list(actions.shape)}")
    return torch.addcmul(offset, scale, actions.clamp(-clip, clip))


class PdActionMap:
    """The mapping's tensors on one device, with an in-place variant for the simulator's targets."""

    def __init__(self, cfg: ActionConfig | None = None, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32):
        self.cfg = cfg or ActionConfig()
        self.offset, self.scale = pd_action_offset_scale(self.cfg, dtype, device)

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        return actions_to_targets(actions, self.offset, self.scale, self.cfg.clip)

    def write(self, actions: torch.Tensor, out: torch.Tensor) -> None:
        """out[:] = targets of ``actions`` (out may be a strided view into Newton's control array)."""
        out.copy_(self(actions))

    def inverse(self, targets: torch.Tensor) -> torch.Tensor:
        """Actions that give ``targets`` (unclamped), [N, 153] -> [N, 153]."""
        return (targets - self.offset) / self.scale
