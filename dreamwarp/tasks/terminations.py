# SPDX-License-Identifier: MIT
"""Episode ends (docs/task.md#terminations): failures (terminated, no bootstrap) vs timeouts (truncated).

Failures, from InterMimic ``compute_humanoid_reset`` / ``compute_hoi_reset`` / ``_compute_reward``:

* ``fall``: root height < 0.3 m (hard-coded in ``_build_termination_heights``; the cfg's 0.15 is
  ignored), only once progress > 1 (absolute progress, not relative to the start: a quirk kept by
  default, ``fall_gate_from_start=False``).
* ``key_body``: mean key-body position error > 0.5 m.
* ``object``: mean object surface-point error > 0.5 m.
* ``ig``: max over (key body k, point n) of |ig - ig_ref| / clamp(|ig_ref|, 0.5) > 2, or the same
  ratio over clamp(|ig|, 0.5); the two max ratios come from a kernel (torch reference:
  :func:`ig_ratios_reference`).
* ``hand_contact``: a per-hand counter of consecutive steps where the reference hand touches and
  the simulated hand does not (:class:`HandContactCounter`) exceeds 10.
* ``nonfinite``: a non-finite observation. InterMimic raises an exception; here the env is ended
  as a failure and the reason is reported so the caller can log or dump it (no host sync).

key_body, object, ig and hand_contact apply only when progress > start + 1.

Timeouts: progress >= L - 1 (clip end) or progress - start >= rollout_length - 1 (= 299). A step
that is both a failure and a timeout counts as terminated.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from dreamwarp.assets.robot import RobotSpec, default_robot, for_robot
from dreamwarp.body_index import index_tensor

FAILURE_REASONS = ("fall", "key_body", "object", "ig", "hand_contact", "nonfinite")
TIMEOUT_REASONS = ("clip_end", "rollout_end")


@dataclass(frozen=True)
class TerminationConfig:
    """Thresholds; defaults from InterMimic (docs/task.md#terminations)."""

    termination_height: float = 0.3  # _build_termination_heights hard-codes 0.3 m (cfg 0.15 ignored)
    fall_min_progress: int = 1  # has_failed *= (progress_buf > 1)
    fall_gate_from_start: bool = False  # False = InterMimic (absolute progress)
    key_body_error: float = 0.5  # human_reset: mean key-body error > 0.5 m
    object_error: float = 0.5  # object_reset: mean object-point error > 0.5 m
    ig_ratio: float = 2.0  # reset_ig: ratio > 2
    ig_ratio_min_norm: float = 0.5  # clamp(|ig|, min=0.5) in the ratio denominator
    hand_contact_max_steps: int = 10  # contact_reset > 10
    check_after_start: int = 1  # kinematic/IG/contact checks only when progress > start + 1
    rollout_length: int = 300  # omomo_train.yaml rolloutLength
    contact_threshold: float = 0.1  # compute_cg_reward contact_thres
    early_termination: bool = True  # enableEarlyTermination; False disables every failure
    left_hand_ids: tuple[int, ...] = default_robot().left_hand_ids  # the robot's (for_robot; default SMPL-X's)
    right_hand_ids: tuple[int, ...] = default_robot().right_hand_ids

    def for_robot(self, robot: RobotSpec) -> TerminationConfig:
        """This config with ``robot``'s hands (see :func:`dreamwarp.assets.robot.for_robot`)."""
        return for_robot(self, robot, {"left_hand_ids": "left_hand_ids", "right_hand_ids": "right_hand_ids"})


@dataclass
class Terminations:
    """terminated [N] bool (failure), truncated [N] bool (timeout, not a failure), reasons name -> [N] bool."""

    terminated: torch.Tensor
    truncated: torch.Tensor
    reasons: dict[str, torch.Tensor]

    @property
    def done(self) -> torch.Tensor:
        return self.terminated | self.truncated


def ig_ratios_reference(
    key_pos: torch.Tensor,
    obj_points: torch.Tensor,
    ref_key_pos: torch.Tensor,
    ref_obj_points: torch.Tensor,
    min_norm: float = 0.5,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Torch reference of the two IG ratios (small N): max_kn |ig - ig_ref| / clamp(|ig_ref|, 0.5) and / clamp(|ig|, 0.5).

    key_pos [N, K, 3], obj_points [N, P, 3] (and the reference ones) -> ([N], [N]).
    """
    ig = key_pos[:, :, None, :] - obj_points[:, None, :, :]
    ig_ref = ref_key_pos[:, :, None, :] - ref_obj_points[:, None, :, :]
    d = (ig - ig_ref).norm(dim=-1)
    r_ref = (d / ig_ref.norm(dim=-1).clamp_min(min_norm)).amax(dim=(1, 2))
    r_sim = (d / ig.norm(dim=-1).clamp_min(min_norm)).amax(dim=(1, 2))
    return r_ref, r_sim


def hand_contact_lost(
    sim_contact: torch.Tensor,
    ref_contact: torch.Tensor,
    left_ids: Sequence[int] | None = None,
    right_ids: Sequence[int] | None = None,
    threshold: float = 0.1,
) -> torch.Tensor:
    """Per hand: the reference hand touches (any label > 0.1) and the sim hand does not: [N, 52] x2 -> [N, 2] bool."""
    out = []
    left_ids = default_robot().left_hand_ids if left_ids is None else left_ids
    right_ids = default_robot().right_hand_ids if right_ids is None else right_ids
    for ids in (list(left_ids), list(right_ids)):
        idx = index_tensor(ids, sim_contact.device)
        ref_any = (ref_contact[:, idx] > threshold).any(-1)
        sim_any = (sim_contact[:, idx] > threshold).any(-1)
        out.append(ref_any & ~sim_any)
    return torch.stack(out, dim=-1)


class HandContactCounter:
    """Consecutive hand-contact-loss steps per env and hand, [N, 2] on device.

    ``update(lost)`` adds one where lost and zeroes elsewhere (InterMimic:
    ``contact_reset = (contact_reset + lost) * lost``); ``reset(env_ids)`` zeroes envs that restart.
    """

    def __init__(self, num_envs: int, device: str | torch.device = "cpu") -> None:
        self.counts = torch.zeros(num_envs, 2, dtype=torch.long, device=device)

    def update(self, lost: torch.Tensor) -> torch.Tensor:
        if lost.shape != self.counts.shape:
            raise ValueError(f"HandContactCounter.update: lost has shape {tuple(lost.shape)}, expected {tuple(self.counts.shape)}")
        lost = lost.to(torch.long)
        self.counts = (self.counts + lost) * lost
        return self.counts

    def exceeded(self, max_steps: int = 10) -> torch.Tensor:
        """[N] bool: any hand counter above ``max_steps``."""
        return (self.counts > max_steps).any(-1)

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Zero the counters of ``env_ids`` (long indices or a bool mask [N]); all when None."""
        if env_ids is None:
            self.counts.zero_()
        elif env_ids.dtype == torch.bool:
            self.counts.masked_fill_(env_ids[:, None], 0)
        else:
            self.counts.index_fill_(0, env_ids, 0)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"counts": self.counts.clone()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.counts.copy_(state["counts"])


def timeouts(
    progress: torch.Tensor, start: torch.Tensor, clip_length: torch.Tensor, rollout_length: int = 300
) -> dict[str, torch.Tensor]:
    """clip_end: progress >= L - 1; rollout_end: progress - start >= rollout_length - 1. [N] each."""
    return {
        "clip_end": progress >= clip_length - 1,
        "rollout_end": (progress - start) >= rollout_length - 1,
    }


def compute_terminations(
    *,
    root_height: torch.Tensor,
    progress: torch.Tensor,
    start: torch.Tensor,
    clip_length: torch.Tensor,
    key_body_error: torch.Tensor,
    object_error: torch.Tensor,
    ig_ratio_ref: torch.Tensor,
    ig_ratio_sim: torch.Tensor,
    hand_contact_exceeded: torch.Tensor,
    obs: torch.Tensor | None = None,
    cfg: TerminationConfig = TerminationConfig(),
) -> Terminations:
    """All of D.4 for N envs; every input is [N] (obs [N, D] only for the non-finite check).

    ``hand_contact_exceeded`` is ``HandContactCounter.exceeded(cfg.hand_contact_max_steps)`` after
    this step's update.
    """
    fall_progress = progress - start if cfg.fall_gate_from_start else progress
    checked = progress > start + cfg.check_after_start
    reasons = {
        "fall": (root_height < cfg.termination_height) & (fall_progress > cfg.fall_min_progress),
        "key_body": (key_body_error > cfg.key_body_error) & checked,
        "object": (object_error > cfg.object_error) & checked,
        "ig": ((ig_ratio_ref > cfg.ig_ratio) | (ig_ratio_sim > cfg.ig_ratio)) & checked,
        "hand_contact": hand_contact_exceeded & checked,
        "nonfinite": (
            ~torch.isfinite(obs).all(dim=-1) if obs is not None else torch.zeros_like(progress, dtype=torch.bool)
        ),
    }
    if not cfg.early_termination:
        for k in ("fall", "key_body", "object", "ig", "hand_contact"):
            reasons[k] = torch.zeros_like(reasons[k])
    terminated = torch.zeros_like(progress, dtype=torch.bool)
    for k in FAILURE_REASONS:
        terminated = terminated | reasons[k]
    limits = timeouts(progress, start, clip_length, cfg.rollout_length)
    reasons.update(limits)
    truncated = (limits["clip_end"] | limits["rollout_end"]) & ~terminated
    return Terminations(terminated=terminated, truncated=truncated, reasons=reasons)
