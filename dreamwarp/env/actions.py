# SPDX-License-Identifier: MIT
"""The action term: policy actions in [-1, 1] -> PD position targets of the robot's hinges (docs/task.md#actions).

The simulator takes PD targets only; :class:`ActionTerm` is the env's mapping, absolute (B.5, below) or
residual (not in the reference code: target = the clip's hinge angles at the frame being stepped to +
``residual_scale`` x the B.5 scale x action, so zero actions are PD tracking of the clip).

B.5 absolute mapping:
target = offset + scale * clamp(a, -1, 1), per DoF in the robot's DoF order (:attr:`RobotSpec.dof_names`).
offset = (hi + lo) / 2 and scale = (hi - lo) / 2 from the joint ranges
(:meth:`dreamwarp.assets.robot.RobotSpec.action_offset_scale`), then the reference's two quirks (both on by
default, :class:`ActionConfig`); for SMPL-X:

* every DoF with |offset| > 0.1 gets offset 0 and scale = scale[0] = pi (this hits the ten
  asymmetric fingertip x hinges, whose range is [-90, 5.625] or [-5.625, 90] degrees);
* L_Knee_z and R_Knee_z (DoF 5 and 17) get scale 5.

With the quirks the scale multiset is 71 x pi, 58 x 0.0982, 22 x 0.9708, 2 x 5 and every offset
is 0, so an action is an absolute joint-angle target normalised by the range (not an offset from
the reference). Targets beyond the joint limits are not clamped (as in the reference); the limit
constraint stops the joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dreamwarp.assets.robot import RobotSpec, default_robot

ACTION_MODES = ("absolute", "residual")


@dataclass
class ActionConfig:
    """PD action mapping (docs/task.md#actions; InterMimic ``_build_pd_action_offset_scale``): target = offset + scale * a.

    The two quirks of the reference are on by default so that a policy's action distribution
    means what it meant in InterMimic.
    """

    clip: float = 1.0  # B.5: actions clamped to [-1, 1] (VecTask wrapper and rl_games)
    offset_quirk: bool = True  # B.5: |offset| > 0.1 -> offset 0, scale = scale[0] (= pi)
    offset_quirk_threshold: float = 0.1  # B.5
    knee_quirk: bool = True  # B.5: DoF 5 (L_Knee_z) and 17 (R_Knee_z) get scale 5 (ASE leftover)
    knee_scale: float = 5.0  # B.5
    knee_dofs: tuple[int, ...] | None = None  # B.5: None = the robot's knee_quirk_dofs (SMPL-X: 5 L_Knee_z, 17 R_Knee_z)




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


class ActionTerm:
    """The env's actions -> PD targets (see the module docstring), on one device.

    ``ActionTerm(mode, cfg, robot, device, residual_scale)``; ``term(actions [N, D], reference_q [N, D] | None)``
    returns the targets [N, D]; ``reference_q`` (the clip's hinge angles at the frame being stepped to) is
    needed in residual mode only (``needs_reference``). ``map`` is the B.5 :class:`PdActionMap`.
    """

    def __init__(self, mode: str = "absolute", cfg: ActionConfig | None = None, robot: RobotSpec | None = None,
                 device: str | torch.device = "cpu", residual_scale: float = 1.0) -> None:
        if mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {mode!r}")
        if not residual_scale > 0:
            raise ValueError(f"residual_scale must be > 0, got {residual_scale}")
        self.mode = mode
        self.map = PdActionMap(cfg, device, robot=robot)
        self.residual_scale = residual_scale * self.map.scale  # [D]
        self.needs_reference = mode == "residual"

    def __call__(self, actions: torch.Tensor, reference_q: torch.Tensor | None = None) -> torch.Tensor:
        a = actions.clamp(-1.0, 1.0)
        if self.mode == "residual":
            if reference_q is None:
                raise ValueError("residual actions need the reference hinge angles (reference_q)")
            return torch.addcmul(reference_q, self.residual_scale, a)
        return self.map(a)
