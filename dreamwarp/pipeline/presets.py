# SPDX-License-Identifier: MIT
"""Pipeline presets: the size of every stage of ``dreamwarp pipeline`` and how a time budget is split.

``tiny`` is ``dreamwarp demo``'s: the whole recipe on the embedded box clips on a laptop CPU (each training
stage is capped by its share of the default 11-minute budget, so a slow machine still finishes; recording,
evaluation and the table are not capped). Its numbers show that every stage runs and how they compare; they are not the
paper's. ``gpu-1k`` is DreamMimic's recipe at 1024 envs (the teacher and student presets of that name, E.2).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from dreamwarp.learn.algorithms.ppo import PPOConfig

STAGES = ("teacher", "rollouts", "world_model", "student", "eval", "table")
BUDGETED = ("teacher", "world_model", "student")  # the stages with a time limit (their runs' own time_limit_s)
BASELINES = ("untrained", "zero")  # untrained: the student's networks at their initial weights; zero: zero actions
STUDENT_CHECKPOINTS = ("latest", "best")


@dataclass(frozen=True)
class PipelinePreset:
    """Sizes of every stage. ``None`` keeps the stage preset's own value."""

    name: str
    teacher_preset: str  # dreamwarp.learn.runners.teacher_presets
    teacher_envs: int | None
    teacher_iterations: int | None
    record_envs: int  # record-rollouts: envs x rows per env
    record_steps: int
    wm_preset: str  # dreamwarp.models.wm_config presets, fitted to the rollouts
    wm_steps: int  # offline world-model gradient steps
    student_preset: str  # dreamwarp.learn.runners.student.STUDENT_PRESETS
    student_envs: int | None
    student_iterations: int | None
    eval_repeats: int = 1  # evaluation runs per clip (a student's: each with its own camera jitter)
    # which student checkpoint the eval stage scores: "latest" (model_<it>.pt, the newest) or "best" (model_best.pt,
    # the best student episode return, DreamMimic's choice; the newest when none was kept)
    student_checkpoint: str = "latest"
    eval_max_steps: int = 1000  # evaluation steps per clip at most (docs/task.md#evaluation: 1000)
    view_steps: int | None = None  # steps of the demo's student recording (None: to the clip's end)
    teacher_ppo: PPOConfig | None = None  # replaces the teacher preset's PPO settings (small test runs)
    student_ppo: PPOConfig | None = None  # replaces the student preset's PPO settings
    student_episode_length: int | None = None
    # the clips the student tracks (StudentRunConfig.reference): "retarget", the teacher's corrected rollouts as the
    # paper's student (docs/reference.md), made into RUN/student/reference/ from the pipeline's teacher
    student_reference: str = "retarget"
    wm_save_every: int = 50  # the world model saves (and the budget is checked) every K steps
    wm_holdout_envs: int = 0  # rollout envs held out of world-model training and evaluated on (eval.json)
    default_budget_minutes: float | None = None  # budget when --budget-minutes is not given (None: no limit)
    # share of the budget for each training stage; the rest (1 - sum) is left to recording, evaluation and table
    budget_shares: dict[str, float] = field(default_factory=lambda: {"teacher": 0.4, "world_model": 0.1, "student": 0.35})

    def __post_init__(self) -> None:
        if set(self.budget_shares) - set(BUDGETED):
            raise ValueError(f"budget_shares: only {BUDGETED} have a time limit, got {sorted(self.budget_shares)}")
        if sum(self.budget_shares.values()) > 1.0 + 1e-9 or any(v <= 0 for v in self.budget_shares.values()):
            raise ValueError(f"budget_shares must be positive and sum to at most 1, got {self.budget_shares}")
        if self.student_checkpoint not in STUDENT_CHECKPOINTS:
            raise ValueError(f"student_checkpoint must be one of {STUDENT_CHECKPOINTS}, got {self.student_checkpoint!r}")

    def replace(self, **changes: object) -> PipelinePreset:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, PipelinePreset] = {
    # sized from BENCHMARKS.md's CPU rates (~50 env-steps/s for the task step, ~3.5 for the tiny student): teacher
    # 16 envs x 32 steps x 8 iterations (4k env-steps), 16 x 100 recorded rows, 200 world-model steps, a student of
    # 4 envs x 16 steps x 8 iterations (the c_RL ramp starts at 8: the demo student is distilled by action matching
    # only), one run per clip. `dreamwarp demo` on the 2-core VM shared with other jobs: 14.4 min wall / 618 CPU-s at
    # load 5 (teacher stopped by its budget after 5 of 8 iterations, student 8 of 8); 35 min / 466 CPU-s at load 14
    "tiny": PipelinePreset(name="tiny", teacher_preset="tiny", teacher_envs=16, teacher_iterations=8,
                           record_envs=16, record_steps=100, wm_preset="tiny", wm_steps=200, student_preset="tiny",
                           student_envs=4, student_iterations=8, eval_repeats=1, eval_max_steps=300, view_steps=150,
                           default_budget_minutes=11.0,
                           # a teacher of minutes completes none of the embedded clips: there is no retarget to track
                           student_reference="mocap"),
    # DreamMimic at 1024 envs: the gpu-1k teacher and student (20,000 iterations each), 1024 envs x 1000 recorded
    # rows, the DreamMimic world model trained offline for 20,000 steps, 8 evaluation runs per clip of the student's
    # best checkpoint (model_best.pt, as DreamMimic keeps it)
    "gpu-1k": PipelinePreset(name="gpu-1k", teacher_preset="gpu-1k", teacher_envs=None, teacher_iterations=None,
                             record_envs=1024, record_steps=1000, wm_preset="default", wm_steps=20_000,
                             student_preset="gpu-1k", student_envs=None, student_iterations=None, eval_repeats=8,
                             student_checkpoint="best", wm_save_every=1000, wm_holdout_envs=64),
}


def student_checkpoint(preset: PipelinePreset, folder: str | Path) -> Path | None:
    """The student checkpoint of the run in ``folder`` that the eval stage scores (``preset.student_checkpoint``):
    model_best.pt for "best" when the run kept one, else the newest model_<it>.pt (None: none)."""
    from dreamwarp.learn.runners.best_checkpoint import best_checkpoint
    from dreamwarp.learn.runners.checkpoint import latest_checkpoint

    best = best_checkpoint(folder) if preset.student_checkpoint == "best" else None
    return best if best is not None else latest_checkpoint(folder)


def get_preset(name: str) -> PipelinePreset:
    if name not in PRESETS:
        raise KeyError(f"unknown pipeline preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]


def stage_budgets(preset: PipelinePreset, budget_minutes: float | None,
                  per_stage_minutes: dict[str, float] | None = None) -> dict[str, float | None]:
    """Seconds each training stage may run (None: no limit): ``per_stage_minutes`` where given, else the stage's
    share of ``budget_minutes`` (default: the preset's)."""
    per_stage = dict(per_stage_minutes or {})
    bad = set(per_stage) - set(BUDGETED)
    if bad:
        raise ValueError(f"stage budgets: {', '.join(sorted(bad))} take no time limit (only {', '.join(BUDGETED)} do)")
    total = budget_minutes if budget_minutes is not None else preset.default_budget_minutes
    out: dict[str, float | None] = {}
    for s in BUDGETED:
        if s in per_stage:
            out[s] = 60.0 * per_stage[s]
        elif total is not None:
            out[s] = 60.0 * total * preset.budget_shares.get(s, 0.0) or None
        else:
            out[s] = None
    return out
