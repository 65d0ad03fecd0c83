# SPDX-License-Identifier: MIT
"""Per-clip rollout bookkeeping shared by evaluation (:mod:`dreamwarp.eval`) and the teacher-corrected reference
(:mod:`dreamwarp.learn.runners.retarget`): the success rule, one clip's best run, and :class:`EvalTracker`, which
accumulates per-env errors on the device (docs/task.md#evaluation). It lives here, below both packages, so that
``dreamwarp.eval`` imports ``dreamwarp.learn`` (the runners it evaluates) and never the other way round.

Per clip, over all its runs: keep the run with the most execution steps (progress at reset), ties -> the smaller
human + object error; that run's errors are the mean over steps 1 .. steps - 1. Success: InterMimic best steps
>= L - 1; DreamMimic >= min(L - 1, rollout_length - 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

EVAL_ROLLOUT_LENGTH = 1000  # InterMimic test configs use rolloutLength / episodeLength 1000 (docs/task.md#evaluation)
# control steps between the host checks "has every run ended?": one sync per 16 steps is free beside the steps,
# and a failing policy's evaluation stops within 16 steps of its last failure instead of 64
STOP_CHECK_EVERY = 16

SUCCESS_RULES = ("intermimic", "dreammimic")


@dataclass(frozen=True)
class MetricsConfig:
    success_rule: str = "intermimic"  # "intermimic": steps >= L - 1; "dreammimic": >= min(L - 1, rollout - 1)
    rollout_length: int = 300  # dm_ref_eval inherits rolloutLength 300
    fps: float = 30.0  # duration = steps / 30

    def __post_init__(self) -> None:
        if self.success_rule not in SUCCESS_RULES:
            raise ValueError(f"success_rule must be one of {SUCCESS_RULES}, got {self.success_rule!r}")

    def success_threshold(self, clip_length: int) -> int:
        if self.success_rule == "intermimic":
            return clip_length - 1
        return min(clip_length - 1, self.rollout_length - 1)


def clip_completed(steps: int, clip_length: int, cfg: MetricsConfig = MetricsConfig()) -> bool:
    """Whether a run of ``steps`` execution steps (the progress of its last step) completed a clip of
    ``clip_length`` frames: ``steps >= cfg.success_threshold(L)`` (InterMimic: L - 1). The one definition that
    evaluation's Succ and the retarget's kept-whole clips share: a run whose last step reached frame L - 1 completed
    the clip even when that step also ended it with a failure termination."""
    return steps >= cfg.success_threshold(clip_length)


@dataclass
class ClipResult:
    """The best run of one clip; errors in cm (NaN if the run has no step in 1 .. steps - 1)."""

    name: str
    object_name: str
    length: int
    steps: int
    success: bool
    human_error_cm: float
    object_error_cm: float
    runs: int



class EvalTracker:
    """Per-env error accumulation and per-clip best-of-runs on one device.

    Use per step, after computing the step's errors and terminations:
    ``record(progress, human_err, object_err)``, then ``end(done)``, then after the env resets
    ``begin(reset_mask, new_clip_ids)``. ``progress`` is the clip frame the errors were measured
    against (0 at an episode's start, so the first recorded step has index 1).
    """

    def __init__(
        self,
        num_envs: int,
        clip_lengths: torch.Tensor,
        device: str | torch.device = "cpu",
        cfg: MetricsConfig = MetricsConfig(),
    ) -> None:
        self.cfg, self.device = cfg, torch.device(device)
        self.clip_lengths = clip_lengths.to(self.device, torch.long)
        m, n = self.clip_lengths.shape[0], num_envs
        self.num_clips = m
        f = dict(device=self.device, dtype=torch.float32)
        self.clip = torch.full((n,), -1, dtype=torch.long, device=self.device)
        self.h_sum, self.o_sum, self.count = torch.zeros(n, **f), torch.zeros(n, **f), torch.zeros(n, **f)
        self.last_h, self.last_o = torch.zeros(n, **f), torch.zeros(n, **f)
        self.last_progress = torch.full((n,), -1, dtype=torch.long, device=self.device)
        self.best_steps = torch.full((m,), -1, dtype=torch.long, device=self.device)
        self.best_h = torch.full((m,), float("nan"), **f)
        self.best_o = torch.full((m,), float("nan"), **f)
        self.runs = torch.zeros(m, dtype=torch.long, device=self.device)

    def begin(self, mask: torch.Tensor, clip_ids: torch.Tensor) -> None:
        """Start episodes of clip ``clip_ids`` [N] where ``mask`` [N] bool."""
        self.clip = torch.where(mask, clip_ids.to(self.device, torch.long), self.clip)
        for t in (self.h_sum, self.o_sum, self.count):
            t.masked_fill_(mask, 0.0)
        self.last_progress.masked_fill_(mask, -1)

    def record(self, progress: torch.Tensor, human_err: torch.Tensor, object_err: torch.Tensor) -> None:
        """Add this step's errors [N] (m) measured at clip frame ``progress`` [N] for envs with a clip."""
        active = self.clip >= 0
        take = (active & (self.last_progress >= 1)).to(torch.float32)  # the previous step is not the last one
        self.h_sum += take * self.last_h
        self.o_sum += take * self.last_o
        self.count += take
        self.last_h = torch.where(active, human_err.float(), self.last_h)
        self.last_o = torch.where(active, object_err.float(), self.last_o)
        self.last_progress = torch.where(active, progress.long(), self.last_progress)

    def end(self, done: torch.Tensor) -> None:
        """Close the episodes of ``done`` [N] envs (execution steps = last recorded progress) and update the bests."""
        valid = done & (self.clip >= 0)
        steps = self.last_progress.clamp_min(0)
        mean_h = self.h_sum / self.count  # NaN when no step in 1 .. steps - 1
        mean_o = self.o_sum / self.count
        m = self.num_clips
        inf = torch.full_like(mean_h, float("inf"))
        env_err = torch.where(valid, torch.nan_to_num(mean_h + mean_o, nan=float("inf")), inf)
        best_err = torch.where(self.best_steps >= 0, torch.nan_to_num(self.best_h + self.best_o, nan=float("inf")),
                               torch.full_like(self.best_h, float("inf")))
        cand_clip = torch.cat([torch.where(valid, self.clip, torch.full_like(self.clip, m)), torch.arange(m, device=self.device)])
        cand_steps = torch.cat([torch.where(valid, steps, torch.full_like(steps, -2)), self.best_steps])
        cand_err = torch.cat([env_err, best_err])
        cand_h = torch.cat([mean_h, self.best_h])
        cand_o = torch.cat([mean_o, self.best_o])
        order = torch.argsort(cand_err, stable=True)  # smaller error first ...
        order = order[torch.argsort(-cand_steps[order], stable=True)]  # ... within more steps first
        rank = torch.arange(order.shape[0], device=self.device)
        first = torch.full((m + 1,), order.shape[0], dtype=torch.long, device=self.device)
        first = first.scatter_reduce(0, cand_clip[order], rank, "amin")[:m]
        chosen = order[first]
        self.best_steps = cand_steps[chosen]
        self.best_h, self.best_o = cand_h[chosen], cand_o[chosen]
        self.runs += torch.bincount(cand_clip[: valid.shape[0]], minlength=m + 1)[:m]
        self.clip = torch.where(valid, torch.full_like(self.clip, -1), self.clip)

    def results(self, clip_names: Sequence[str], clip_objects: Sequence[str]) -> list[ClipResult]:
        """Per-clip best runs (host side), including clips never evaluated (runs = 0)."""
        if len(clip_names) != self.num_clips or len(clip_objects) != self.num_clips:
            raise ValueError(f"need {self.num_clips} clip names and objects, got {len(clip_names)} and {len(clip_objects)}")
        steps, h, o = self.best_steps.tolist(), (self.best_h * 100).tolist(), (self.best_o * 100).tolist()
        lengths, runs = self.clip_lengths.tolist(), self.runs.tolist()
        out = []
        for i in range(self.num_clips):
            ok = runs[i] > 0 and clip_completed(steps[i], lengths[i], self.cfg)
            out.append(ClipResult(clip_names[i], clip_objects[i], lengths[i], steps[i], ok, h[i], o[i], runs[i]))
        return out
