# SPDX-License-Identifier: MIT
"""Reference state initialisation (RSI) and the physical-state buffer (PSI), docs/task.md#initialisation.

Everything runs on the device with no per-env Python loops and no host syncs:

* :func:`sample_clips` - uniform over the clips of each env's object type (training);
  :func:`sample_clips_balanced` - p ~ 1 / (visits + 1) (evaluation, F).
* :func:`sample_start_frames` - ``start``: frame 0; ``random``: uniform over
  [0, max(1, L - rollout_length)); ``hybrid``: frame 0 with probability hybridInitProb (0.1),
  otherwise p(t) ~ 1 / sum_slots ref_reward[clip, :, t] over the same window (hard starts more often).
* :func:`sample_psi_slots` - slot with p ~ ref_reward[clip, :, t].
* :class:`PhysicalStateBuffer` - ``ref_reward`` [M, psi, T] (slot 0 = 1 for the MoCap state,
  others 0) and stored init states [M, psi, T, 332]. During rollouts the sim state is recorded
  each step; when envs reset, states the policy actually reached are written into the slots
  (score update rule of D.6) and slot scores decay by (1 - 1e-5). Only clips longer than the
  rollout length take part; an ``eligible`` mask restricts updates to e.g. student-driven envs.
  PSI states only initialise episodes; they are never a tracking target.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dreamwarp.assets.robot import default_robot
from dreamwarp.tasks.state_types import BodyState

def init_state_layout(num_dofs: int) -> tuple[tuple[str, int], ...]:
    """(name, width) of the init vector for a robot of ``num_dofs`` hinges: 26 + 2 D values."""
    return (
        ("root_pos", 3),
        ("root_quat", 4),
        ("root_lin_vel", 3),
        ("root_ang_vel", 3),
        ("joint_q", num_dofs),
        ("joint_qd", num_dofs),
        ("obj_pos", 3),
        ("obj_quat", 4),
        ("obj_lin_vel", 3),
        ("obj_ang_vel", 3),
    )


# InterMimic hoi_refs layout (docs/task.md#initialisation), default robot: 3 + 4 + 3 + 3 + 153 + 153 + 3 + 4 + 3 + 3 = 332
INIT_STATE_LAYOUT: tuple[tuple[str, int], ...] = init_state_layout(default_robot().num_dofs)
INIT_STATE_DIM = sum(d for _, d in INIT_STATE_LAYOUT)
_FIXED_WIDTH = INIT_STATE_DIM - 2 * default_robot().num_dofs  # 26: everything but the hinges
START_MODES = ("start", "random", "hybrid")


@dataclass(frozen=True)
class ReferenceInitConfig:
    """RSI/PSI settings; defaults = InterMimic omomo_train.yaml (docs/task.md#initialisation)."""

    mode: str = "hybrid"  # stateInit: Hybrid ("start" for evaluation)
    hybrid_init_prob: float = 0.1  # hybridInitProb
    rollout_length: int = 300  # rolloutLength
    psi: int = 3  # physicalBufferSize
    psi_decay: float = 1e-5  # ref_reward[:, 1:] *= (1 - 1e-5)
    psi_min_run: int = 30  # only runs with end > start + 30 score
    psi_margin: int = 10  # frames [start + 10, end - 10) get a score
    psi_score_threshold: float = 0.5  # a slot is overwritten when the score > 0.5
    student_only: bool = False  # DreamMimic useStudentRewardCurriculum: update only from eligible envs

    def __post_init__(self) -> None:
        if self.mode not in START_MODES:
            raise ValueError(f"ReferenceInitConfig.mode must be one of {START_MODES}, got {self.mode!r}")
        if self.psi < 1:
            raise ValueError(f"ReferenceInitConfig.psi must be >= 1, got {self.psi}")


def pack_init_state(state: BodyState) -> torch.Tensor:
    """A sim state [N] -> the init vector [N, 26 + 2 D] (332 for SMPL-X; root velocities = body 0 velocities)."""
    parts = {
        "root_pos": state.root_pos,
        "root_quat": state.root_quat,
        "root_lin_vel": state.body_lin_vel[:, 0],
        "root_ang_vel": state.body_ang_vel[:, 0],
        "joint_q": state.joint_q,
        "joint_qd": state.joint_qd,
        "obj_pos": state.obj_pos,
        "obj_quat": state.obj_quat,
        "obj_lin_vel": state.obj_lin_vel,
        "obj_ang_vel": state.obj_ang_vel,
    }
    return torch.cat([parts[name] for name, _ in INIT_STATE_LAYOUT], dim=-1)  # the order does not depend on D


def init_state_dim(num_dofs: int) -> int:
    """Width of the init vector of a robot with ``num_dofs`` hinges (332 for SMPL-X)."""
    return _FIXED_WIDTH + 2 * num_dofs


def unpack_init_state(x: torch.Tensor, num_dofs: int | None = None) -> dict[str, torch.Tensor]:
    """[..., 26 + 2 D] -> named views (root_pos, root_quat, root_lin_vel, ..., obj_ang_vel); D = num_dofs
    (default: the default robot's, 153)."""
    num_dofs = default_robot().num_dofs if num_dofs is None else num_dofs
    if x.shape[-1] != init_state_dim(num_dofs):
        raise ValueError(f"init state has {x.shape[-1]} values, expected {init_state_dim(num_dofs)}")
    out, start = {}, 0
    for name, dim in init_state_layout(num_dofs):
        out[name] = x[..., start : start + dim]
        start += dim
    return out


# ---------------------------------------------------------------------------- sampling
def sample_clips(env_object: torch.Tensor, clip_object: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform clip of each env's object type: [n] object ids, [M] clip object ids -> [n] clip ids.

    Every env object must have at least one clip (check once with :func:`check_object_coverage`).
    """
    w = (clip_object[None, :] == env_object[:, None]).to(torch.float32)
    return torch.multinomial(w, 1, generator=generator).squeeze(1)


def sample_clips_balanced(
    env_object: torch.Tensor, clip_object: torch.Tensor, visits: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Evaluation clip choice, p ~ 1 / (visits + 1) among the env's object clips -> [n]."""
    w = (clip_object[None, :] == env_object[:, None]).to(torch.float32) / (visits.to(torch.float32)[None, :] + 1.0)
    return torch.multinomial(w, 1, generator=generator).squeeze(1)


def check_object_coverage(env_object: torch.Tensor, clip_object: torch.Tensor) -> None:
    """Raise ValueError if some env's object type has no clip (one host sync; call at setup)."""
    missing = sorted(set(env_object.tolist()) - set(clip_object.tolist()))
    if missing:
        raise ValueError(f"no clips for object ids {missing}; every env's object needs at least one clip")


def start_window(clip_lengths: torch.Tensor, rollout_length: int) -> torch.Tensor:
    """Number of admissible start frames max(1, L - rollout_length): [M] -> [M]."""
    return (clip_lengths - rollout_length).clamp_min(1)


def sample_start_frames(
    clip_ids: torch.Tensor,
    clip_lengths: torch.Tensor,
    ref_reward: torch.Tensor,
    cfg: ReferenceInitConfig = ReferenceInitConfig(),
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Start frame per env: clip_ids [n], clip_lengths [M], ref_reward [M, psi, T] -> [n] long."""
    n, device = clip_ids.shape[0], clip_ids.device
    if cfg.mode == "start":
        return torch.zeros(n, dtype=torch.long, device=device)
    window = start_window(clip_lengths[clip_ids], cfg.rollout_length)  # [n]
    if cfg.mode == "random":
        u = torch.rand(n, device=device, generator=generator)
        return torch.minimum((u * window).long(), window - 1)
    t = torch.arange(ref_reward.shape[-1], device=device)
    score = ref_reward[clip_ids].sum(dim=1)  # [n, T]
    w = torch.where(t[None, :] < window[:, None], 1.0 / score.clamp_min(1e-12), torch.zeros_like(score))
    frames = torch.multinomial(w, 1, generator=generator).squeeze(1)
    at_zero = torch.rand(n, device=device, generator=generator) < cfg.hybrid_init_prob
    return torch.where(at_zero, torch.zeros_like(frames), frames)


def sample_psi_slots(
    ref_reward: torch.Tensor, clip_ids: torch.Tensor, frames: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """PSI slot per env with p ~ ref_reward[clip, :, t]: -> [n] long."""
    w = ref_reward[clip_ids, :, frames]  # [n, psi]
    return torch.multinomial(w, 1, generator=generator).squeeze(1)


# ---------------------------------------------------------------------------- PSI buffer
class PhysicalStateBuffer:
    """PSI buffer of D.6 on one device.

    clip_lengths [M] long; mocap_states [M, T, 332] (the clip's own init states, padded to T; 26 + 2 D
    for a robot of ``num_dofs`` D hinges, default the default robot's); num_envs N. Holds ``ref_reward`` [M, psi, T], ``states`` [M, psi, T, 332] (every slot starts as
    the MoCap state, as InterMimic repeats it) and, when psi > 1, a per-env history
    [N, rollout_length, 332] of the recorded sim states indexed by ``progress - start``.
    """

    def __init__(
        self,
        clip_lengths: torch.Tensor,
        mocap_states: torch.Tensor,
        num_envs: int,
        cfg: ReferenceInitConfig = ReferenceInitConfig(),
        num_dofs: int | None = None,
    ) -> None:
        width = init_state_dim(default_robot().num_dofs if num_dofs is None else num_dofs)
        if mocap_states.dim() != 3 or mocap_states.shape[-1] != width:
            raise ValueError(f"mocap_states must be [M, T, {width}], got {tuple(mocap_states.shape)}")
        if clip_lengths.shape[0] != mocap_states.shape[0]:
            raise ValueError(f"{clip_lengths.shape[0]} clip lengths for {mocap_states.shape[0]} clips")
        m, t, _ = mocap_states.shape
        self.cfg = cfg
        self.device = mocap_states.device
        self.clip_lengths = clip_lengths.to(self.device, torch.long)
        self.ref_reward = torch.zeros(m, cfg.psi, t, device=self.device)
        self.ref_reward.select(1, 0).fill_(1.0)
        self.states = mocap_states[:, None].repeat(1, cfg.psi, 1, 1).contiguous()
        self.history = (
            torch.zeros(num_envs, cfg.rollout_length, width, device=self.device) if cfg.psi > 1 else None
        )

    @property
    def num_frames(self) -> int:
        return self.ref_reward.shape[-1]

    def sample(self, clip_ids: torch.Tensor, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """RSI for resetting envs: clip_ids [n] -> (frames [n], slots [n], init states [n, 332])."""
        frames = sample_start_frames(clip_ids, self.clip_lengths, self.ref_reward, self.cfg, generator)
        slots = sample_psi_slots(self.ref_reward, clip_ids, frames, generator)
        return frames, slots, self.states[clip_ids, slots, frames]

    def record(self, state: torch.Tensor, progress: torch.Tensor, start: torch.Tensor) -> None:
        """Store this step's packed sim state [N, 332] at index progress - start (no-op when psi = 1)."""
        if self.history is None:
            return
        idx = (progress - start).clamp(0, self.cfg.rollout_length - 1)
        self.history[torch.arange(state.shape[0], device=self.device), idx] = state

    def update(
        self,
        done: torch.Tensor,
        clip_ids: torch.Tensor,
        start: torch.Tensor,
        progress: torch.Tensor,
        eligible: torch.Tensor | None = None,
    ) -> None:
        """Score update on resets (D.6); all inputs [N] for every env, ``done`` marks the resetting ones.

        1. each resetting env (eligible, clip longer than the rollout, end > start + 30) scores every
           t in [start + 10, end - 10) by (end - t) / (end_i - t), end_i = min(L, start + rollout);
        2. max over envs per (clip, t) (ties -> lowest env index);
        3. where the score > 0.5, t <= L - rollout and 0 < t - start < rollout, the lowest-scoring slot
           among 1..psi-1 takes (score, recorded state);
        4. slots 1.. decay by (1 - 1e-5) whenever some eligible long-clip env reset.
        """
        cfg = self.cfg
        if cfg.psi <= 1:
            return
        if cfg.student_only and eligible is None:
            raise ValueError("ReferenceInitConfig.student_only is set: pass the eligible (student-driven) env mask")
        n, m, t_max, r = done.shape[0], self.ref_reward.shape[0], self.num_frames, cfg.rollout_length
        length = self.clip_lengths[clip_ids]
        active = done & (length > r)
        if eligible is not None:
            active = active & eligible
        scored = active & (progress > start + cfg.psi_min_run)
        t = torch.arange(t_max, device=self.device)[None, :]
        end_i = torch.minimum(length, start + r)[:, None]
        valid = scored[:, None] & (t >= start[:, None] + cfg.psi_margin) & (t < progress[:, None] - cfg.psi_margin)
        denom = (end_i - t).clamp_min(1).to(torch.float32)
        score = torch.where(valid, (progress[:, None] - t).to(torch.float32) / denom, torch.full_like(denom, -1.0))
        flat = (clip_ids[:, None] * t_max + t).reshape(-1)
        best = torch.full((m * t_max,), -1.0, device=self.device).scatter_reduce(0, flat, score.reshape(-1), "amax")
        env = torch.arange(n, device=self.device)[:, None].expand(n, t_max)
        is_best = valid & (score == best[flat].view(n, t_max))
        cand = torch.where(is_best, env, torch.full_like(env, n)).reshape(-1)
        best_env = torch.full((m * t_max,), n, device=self.device, dtype=torch.long).scatter_reduce(0, flat, cand, "amin")

        best, best_env = best.view(m, t_max), best_env.view(m, t_max)
        has_env = best_env < n
        env_safe = torch.where(has_env, best_env, torch.zeros_like(best_env))
        idx = torch.arange(t_max, device=self.device)[None, :] - start[env_safe]  # [M, T]
        lengths = self.clip_lengths[:, None]
        accept = (
            has_env
            & (best > cfg.psi_score_threshold)
            & (lengths > r)
            & (torch.arange(t_max, device=self.device)[None, :] <= lengths - r)
            & (idx > 0)
            & (idx < r)
        )
        slot = 1 + self.ref_reward[:, 1:].argmin(dim=1)  # [M, T]
        mi = torch.arange(m, device=self.device)[:, None].expand(m, t_max)
        ti = torch.arange(t_max, device=self.device)[None, :].expand(m, t_max)
        old_r = self.ref_reward[mi, slot, ti]
        old_s = self.states[mi, slot, ti]
        new_s = self.history[env_safe, idx.clamp(0, r - 1)]
        self.ref_reward[mi, slot, ti] = torch.where(accept, best, old_r)
        self.states[mi, slot, ti] = torch.where(accept[..., None], new_s, old_s)
        decay = torch.where(active.any(), 1.0 - cfg.psi_decay, 1.0)
        self.ref_reward[:, 1:] *= decay

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"ref_reward": self.ref_reward.clone(), "states": self.states.clone()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.ref_reward.copy_(state["ref_reward"])
        self.states.copy_(state["states"])
