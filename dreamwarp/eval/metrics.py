# SPDX-License-Identifier: MIT
"""Evaluation metrics exactly as InterMimic / DreamMimic compute them (docs/task.md#evaluation).

Per step (meters): ``human_error`` = mean over the 21 key bodies of |p_ref - p_sim|;
``object_error`` = mean over the transformed object surface points of |x_sim - x_ref|.
Per clip, over all its evaluation runs: keep the run with the most execution steps (progress at
reset), ties -> the smaller human + object error; that run's errors are the mean over steps
1 .. steps - 1 (the step index is the progress at which the error was measured, so the final,
terminating step is excluded). Success: InterMimic best steps >= L - 1; DreamMimic
>= min(L - 1, rollout_length - 1) (dm_ref_eval inherits rolloutLength 300).
Reported: Succ (%) = successes / evaluated clips, Time = mean best steps, E_r and E_o = means over
evaluated clips in cm; per object and overall (the DreamMimic paper's "Succ / Time / E_r / E_o").

:class:`EvalTracker` (:mod:`dreamwarp.tasks.clip_metrics`, shared with the retarget of
:mod:`dreamwarp.learn.runners.retarget`) accumulates per-env errors for N envs on the device and folds finished
episodes into per-clip bests with no host syncs; only :meth:`EvalTracker.results` reads back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from dreamwarp.tasks.clip_metrics import (  # noqa: F401 - re-exported: evaluation's names for the shared pieces
    SUCCESS_RULES,
    ClipResult,
    EvalTracker,
    MetricsConfig,
    clip_completed,
)
from dreamwarp.tasks.tracking_error import key_body_error, object_point_error


def human_error(sim_body_pos: torch.Tensor, ref_body_pos: torch.Tensor, key_body_ids: Sequence[int] | None = None) -> torch.Tensor:
    """Per-step human error (m) over the robot's key bodies (default: the default robot's): [N, B, 3] x2 -> [N]."""
    return key_body_error(sim_body_pos, ref_body_pos, key_body_ids)


def object_error(sim_points: torch.Tensor, ref_points: torch.Tensor) -> torch.Tensor:
    """Per-step object error (m): [N, P, 3] x2 -> [N]."""
    return object_point_error(sim_points, ref_points)


@dataclass
class SummaryRow:
    """Aggregate over a set of evaluated clips."""

    clips: int
    success_rate: float  # percent
    time: float  # mean best execution steps
    duration_s: float  # time / fps
    e_r_cm: float
    e_o_cm: float
    successful: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def _nanmean(values: Sequence[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return sum(finite) / len(finite) if finite else float("nan")


def summarize_clips(results: Sequence[ClipResult], fps: float = 30.0) -> SummaryRow:
    """Succ / Time / E_r / E_o over the evaluated clips (runs > 0); errors skip NaN clips."""
    ev = [r for r in results if r.runs > 0]
    if not ev:
        nan = float("nan")
        return SummaryRow(0, nan, nan, nan, nan, nan)
    time = sum(r.steps for r in ev) / len(ev)
    return SummaryRow(
        clips=len(ev),
        success_rate=100.0 * sum(r.success for r in ev) / len(ev),
        time=time,
        duration_s=time / fps,
        e_r_cm=_nanmean([r.human_error_cm for r in ev]),
        e_o_cm=_nanmean([r.object_error_cm for r in ev]),
        successful=[r.name for r in ev if r.success],
        failed=[r.name for r in ev if not r.success],
    )


def summarize(results: Sequence[ClipResult], fps: float = 30.0) -> dict[str, SummaryRow]:
    """Rows per object (sorted) plus ``"all"``."""
    objects = sorted({r.object_name for r in results if r.runs > 0})
    rows = {obj: summarize_clips([r for r in results if r.object_name == obj], fps) for obj in objects}
    rows["all"] = summarize_clips(results, fps)
    return rows
