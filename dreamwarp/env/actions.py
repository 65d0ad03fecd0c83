# SPDX-License-Identifier: MIT
"""Policy actions in [-1, 1] -> PD position targets of the robot's hinges (docs/task.md#actions).

target = offset + scale * clamp(a, -1, 1), per DoF in the robot's DoF order (:attr:`RobotSpec.dof_names`).
offset = (hi + lo) / 2 and scale = (hi - lo) / 2 from the joint ranges
(:meth:`dreamwarp.assets.robot.RobotSpec.action_offset_scale`), then the reference's two quirks (both on by
default, :class:`dreamwarp.sim.config.ActionConfig`); for SMPL-X:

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

from dreamwarp.assets.robot import RobotSpec, default_robot
from dreamwarp.sim.config import ActionConfig


def pd_action_offset_scale(
    cfg: ActionConfig | None = None, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu",
    robot: RobotSpec | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-DoF offset [D] and scale [D] of the PD action mapping of ``robot`` (default robot; D = 153 for SMPL-X)."""
    cfg = cfg or ActionConfig()
    return (robot or default_robot()).action_offset_scale(
        offset_quirk=cfg.offset_quirk, offset_quirk_threshold=cfg.offset_quirk_threshold, knee_quirk=cfg.knee_quirk,
        knee_scale=cfg.knee_scale, knee_dofs=cfg.knee_dofs, dtype=dtype, device=device)


def actions_to_targets(actions: torch.Tensor, offset: torch.Tensor, scale: torch.Tensor, clip: float = 1.0) -> torch.Tensor:
    """PD targets [N, D] from actions [N, D] (clamped to [-clip, clip]); offset, scale [D]."""
    if actions.shape[-1] != offset.shape[-1]:
        raise ValueError(f"actions must have {offset.shape[-1]} columns (one per hinge), got shape {list(actions.shape)}")
    return torch.addcmul(offset, scale, actions.clamp(-clip, clip))


class PdActionMap:
    """The mapping's tensors on one device, with an in-place variant for the simulator's targets."""

    def __init__(self, cfg: ActionConfig | None = None, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
                 robot: RobotSpec | None = None):
        self.cfg = cfg or ActionConfig()
        self.offset, self.scale = pd_action_offset_scale(self.cfg, dtype, device, robot)

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        return actions_to_targets(actions, self.offset, self.scale, self.cfg.clip)

    def write(self, actions: torch.Tensor, out: torch.Tensor) -> None:
        """out[:] = targets of ``actions`` (out may be a strided view into Newton's control array)."""
        out.copy_(self(actions))

    def inverse(self, targets: torch.Tensor) -> torch.Tensor:
        """Actions that give ``targets`` (unclamped), [N, D] -> [N, D]."""
        return (targets - self.offset) / self.scale
