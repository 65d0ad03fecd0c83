# SPDX-License-Identifier: MIT
"""The pipeline's stages, each the library function of its command (not a subprocess).

Every stage is ``fn(ctx, resume, budget_s) -> StageOutcome``; ``resume`` is set when an earlier attempt of the
stage started (its run folder is continued with the stage's own resume: the same weights, iteration and random
streams), ``budget_s`` is the seconds it may still run (None: no limit). Layout of a run folder::

    RUN/teacher/        train-teacher run (model_<it>.pt, config.json, metrics.jsonl)
    RUN/rollouts/       record-rollouts of the teacher, camera on
    RUN/world_model/    train-wm run on the rollouts (checkpoint.pt, config.json)
    RUN/student/        train-student run warm-started from the world model
    RUN/eval/<name>.json, <name>.csv   evaluation of each policy (teacher, student, baselines)
    RUN/table.md        the paper-layout table of every evaluated policy
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from dreamwarp.learn.runners.checkpoint import latest_checkpoint, load_checkpoint
from dreamwarp.learn.runners.metrics_sink import read_metrics
from dreamwarp.pipeline.presets import PipelinePreset

TEACHER_DIR, ROLLOUTS_DIR, WM_DIR, STUDENT_DIR, EVAL_DIR, TABLE_NAME = (
    "teacher", "rollouts", "world_model", "student", "eval", "table.md")
RUNNER_METRICS = ("episode/return", "episode/length", "reward/mean_step", "perf/steps_per_s")


@dataclass
class PipelineConfig:
    """What ``dreamwarp pipeline`` is asked to run (stored in pipeline.json; a resume must agree except in
    :data:`RESUMABLE`)."""

    preset: str = "tiny"  # pipeline preset (dreamwarp.pipeline.presets)
    data: str | None = None  # clip file or folder (default: the embedded clips)
    assets: str | None = None  # object assets folder
    object_name: str | None = None  # the object of the teacher and student
    device: str = "cpu"
    seed: int = 0
    budget_minutes: float | None = None  # whole-run budget split over the training stages by the preset's shares
    stage_minutes: dict[str, float] = field(default_factory=dict)  # per-stage budgets (minutes), overriding the split
    baselines: tuple[str, ...] = ("untrained",)  # extra policies evaluated (dreamwarp.pipeline.presets.BASELINES)
    reference: str | None = None  # the student's reference, mocap or retarget (None: the preset's student_reference)
    reference_data: str | None = None  # retargeted clips (ours or InterMimic's) instead of the teacher's retarget


RESUMABLE = ("device", "budget_minutes", "stage_minutes")


@dataclass
class StageOutcome:
    checkpoint: str | None
    env_steps: int
    metrics: dict[str, Any]
    hit_budget: bool = False
    interrupted: str | None = None  # the signal that stopped a training stage


@dataclass
class PipelineContext:
    run: Path
    cfg: PipelineConfig
    preset: PipelinePreset
    records: dict[str, Any]  # stage -> its StageRecord (read the outputs of earlier stages)
    progress: bool = True


def _runner_metrics(runner: Any, previous: dict[str, Any], out: Path) -> dict[str, Any]:
    rows = runner.history or read_metrics(out)[-1:]
    if not rows:
        return dict(previous)
    last = rows[-1]
    return {"iteration": runner.iteration} | {k: float(last[k]) for k in RUNNER_METRICS if k in last}


def _teacher_config(ctx: PipelineContext, budget_s: float | None):
    from dreamwarp.learn.runners.teacher import TeacherRunConfig

    p, c = ctx.preset, ctx.cfg
    cfg = TeacherRunConfig.from_preset(p.teacher_preset, data=c.data, assets=c.assets, object_name=c.object_name,
                                       device=c.device, num_envs=p.teacher_envs, iterations=p.teacher_iterations,
                                       seed=c.seed, time_limit_s=budget_s)
    return dataclasses.replace(cfg, ppo=p.teacher_ppo) if p.teacher_ppo is not None else cfg


def teacher_stage(ctx: PipelineContext, resume: bool, budget_s: float | None) -> StageOutcome:
    """train-teacher (dreamwarp.learn.runners.teacher.train_teacher) in RUN/teacher."""
    from dreamwarp.learn.runners.teacher import train_teacher

    out = ctx.run / TEACHER_DIR
    cfg = _teacher_config(ctx, budget_s)
    runner = train_teacher(cfg, out, resume=resume and latest_checkpoint(out) is not None)
    ckpt = latest_checkpoint(out)
    return StageOutcome(str(ckpt) if ckpt else None, runner.iteration * cfg.num_envs * cfg.ppo.horizon,
                        _runner_metrics(runner, ctx.records["teacher"].metrics, out),
                        hit_budget=runner.interrupted is None and runner.iteration < cfg.iterations,
                        interrupted=runner.interrupted)


def rollouts_stage(ctx: PipelineContext, resume: bool, budget_s: float | None) -> StageOutcome:
    """record-rollouts (dreamwarp.learn.rollouts.record.record_teacher_rollouts) of the teacher into RUN/rollouts;
    an interrupted recording is recorded again."""
    from dreamwarp.learn.rollouts.record import record_teacher_rollouts

    p, out = ctx.preset, ctx.run / ROLLOUTS_DIR
    summary = record_teacher_rollouts(ctx.records["teacher"].checkpoint, out, steps=p.record_steps, num_envs=p.record_envs,
                                      device=ctx.cfg.device, seed=ctx.cfg.seed, overwrite=True,
                                      progress=ctx.progress)
    return StageOutcome(str(out), p.record_steps * p.record_envs, summary)


def world_model_stage(ctx: PipelineContext, resume: bool, budget_s: float | None) -> StageOutcome:
    """train-wm (dreamwarp.learn.world_model.run.train_world_model) on RUN/rollouts into RUN/world_model, in pieces of
    ``wm_save_every`` steps (each a resume of the last): the budget is checked between them."""
    from dreamwarp.learn.world_model.run import (
        CHECKPOINT_NAME,
        WorldModelRunConfig,
        train_world_model,
    )

    p, c, out = ctx.preset, ctx.cfg, ctx.run / WM_DIR
    ckpt = out / CHECKPOINT_NAME
    resume = resume and ckpt.is_file()
    step = int(load_checkpoint(ckpt, "cpu", allow_unversioned=True)["step"]) if resume else 0
    every = max(1, min(p.wm_save_every, p.wm_steps))
    t0, hit, result = time.perf_counter(), False, None
    with tqdm(total=p.wm_steps, initial=step, unit="step", desc="world model", disable=not ctx.progress,
              dynamic_ncols=True) as bar:
        while step < p.wm_steps or result is None:
            target = min(p.wm_steps, (step // every + 1) * every)
            run = WorldModelRunConfig(rollouts=str(ctx.run / ROLLOUTS_DIR), preset=p.wm_preset, device=c.device, steps=target,
                                      seed=c.seed, holdout_envs=p.wm_holdout_envs, save_every=every, log_every=min(every, 50))
            result = train_world_model(run, out, resume=resume)
            bar.update(result.step - step)
            step, resume = result.step, True
            if result.interrupted is not None:  # Ctrl-C / SIGTERM: it saved; the pipeline stops here (--resume continues)
                break
            if step < p.wm_steps and budget_s is not None and time.perf_counter() - t0 > budget_s:
                hit = True
                break
    rows = read_metrics(out)
    metrics = {"step": step} | {k: float(v) for k, v in (rows[-1] if rows else {}).items()
                                if k in ("loss", "kl", "image", "obj_pos_err_cm", "seq_steps_per_s")}
    if result.eval is not None:
        metrics["holdout"] = result.eval
    cfg = result.config.replay
    return StageOutcome(str(out), step * cfg.batch * cfg.length, metrics, hit_budget=hit, interrupted=result.interrupted)


def _student_config(ctx: PipelineContext, budget_s: float | None):
    from dreamwarp.learn.runners.student import StudentRunConfig

    p, c = ctx.preset, ctx.cfg
    cfg = StudentRunConfig.from_preset(p.student_preset, teachers=[ctx.records["teacher"].checkpoint],
                                       world_model=ctx.records["world_model"].checkpoint, device=c.device,
                                       num_envs=p.student_envs, iterations=p.student_iterations, seed=c.seed,
                                       time_limit_s=budget_s, episode_length=p.student_episode_length,
                                       reference=c.reference or ("retarget" if c.reference_data else p.student_reference),
                                       reference_data=c.reference_data)
    if p.student_ppo is not None:
        cfg = dataclasses.replace(cfg, algorithm=dataclasses.replace(cfg.algorithm, ppo=p.student_ppo))
    return cfg


def student_stage(ctx: PipelineContext, resume: bool, budget_s: float | None) -> StageOutcome:
    """train-student (dreamwarp.learn.runners.student.train_student) from the teacher and the world model."""
    from dreamwarp.learn.runners.student import train_student
    from dreamwarp.pipeline.presets import student_checkpoint

    out = ctx.run / STUDENT_DIR
    cfg = _student_config(ctx, budget_s)
    runner = train_student(cfg, out, resume=resume and latest_checkpoint(out) is not None)
    ckpt = student_checkpoint(ctx.preset, out)  # model_best.pt or the newest (PipelinePreset.student_checkpoint)
    return StageOutcome(str(ckpt) if ckpt else None, runner.iteration * cfg.num_envs * cfg.algorithm.ppo.horizon,
                        _runner_metrics(runner, ctx.records["student"].metrics, out),
                        hit_budget=runner.interrupted is None and runner.iteration < cfg.iterations,
                        interrupted=runner.interrupted)


def untrained_student(checkpoint: str | Path, device: str, seed: int):
    """(adapter, run config) of a student with the run's networks at freshly seeded initial weights."""
    from dreamwarp.eval.policy_adapter import StudentAdapter
    from dreamwarp.learn.runners.student import read_run_config
    from dreamwarp.models.student_policy import StudentPolicy
    from dreamwarp.models.world_model import WorldModel

    cfg = dataclasses.replace(read_run_config(checkpoint), device=device, compile=False)
    torch.manual_seed(seed)
    policy, model = StudentPolicy(cfg.policy).to(device).eval(), WorldModel(cfg.wm_config).to(device).eval()
    return StudentAdapter(policy, model), cfg


def evaluate_named(ctx: PipelineContext, name: str):
    """The EvalReport of one policy: teacher, student (their checkpoints through evaluate_checkpoint), untrained
    (the student's networks untrained) or zero (zero actions in the teacher's env)."""
    from dreamwarp.eval.evaluate import evaluate_checkpoint, evaluate_policy
    from dreamwarp.learn.runners.teacher import load_teacher

    c, repeats = ctx.cfg, ctx.preset.eval_repeats
    teacher, student = ctx.records["teacher"].checkpoint, ctx.records["student"].checkpoint
    if name in ("teacher", "student"):
        return evaluate_checkpoint(teacher if name == "teacher" else student, device=c.device, repeats=repeats)
    if name == "untrained":
        adapter, cfg = untrained_student(student, c.device, c.seed)
        return evaluate_policy(adapter, cfg, repeats=repeats)
    if name == "zero":
        _, cfg = load_teacher(teacher, c.device)
        return evaluate_policy(None, dataclasses.replace(cfg, compile=False), repeats=repeats)
    raise ValueError(f"unknown policy {name!r} to evaluate")


def eval_stage(ctx: PipelineContext, resume: bool, budget_s: float | None) -> StageOutcome:
    """Evaluate the teacher, the student and the baselines (docs/task.md#evaluation) into RUN/eval/<name>.json and
    .csv; a resumed stage keeps the evaluations already written."""
    from dreamwarp.eval.tables import write_clip_csv, write_json

    out = ctx.run / EVAL_DIR
    names = ["teacher", "student", *ctx.cfg.baselines]
    metrics, steps = {}, 0
    for name in tqdm(names, desc="evaluation", unit="policy", disable=not ctx.progress, dynamic_ncols=True):
        path = out / f"{name}.json"
        if not path.is_file():
            report = evaluate_named(ctx, name)
            write_clip_csv(report.results, out / f"{name}.csv")
            write_json(report.rows, report.results, path, meta={"policy": name, "env_steps": report.env_steps,
                                                                "repeats": ctx.preset.eval_repeats, **report.reference})
        doc = read_eval(path)
        metrics[name] = doc["summary"].get("all", {})
        steps += int(doc["meta"].get("env_steps", 0))
    return StageOutcome(str(out), steps, metrics)


def read_eval(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


def table_stage(ctx: PipelineContext, resume: bool, budget_s: float | None) -> StageOutcome:
    """The paper-layout table of every evaluated policy into RUN/table.md."""
    from dreamwarp.pipeline.table import write_run_table

    path = write_run_table(ctx.run, ["teacher", "student", *ctx.cfg.baselines])
    return StageOutcome(str(path), 0, {})


STAGE_FUNCTIONS: dict[str, Callable[[PipelineContext, bool, float | None], StageOutcome]] = {
    "teacher": teacher_stage, "rollouts": rollouts_stage, "world_model": world_model_stage, "student": student_stage,
    "eval": eval_stage, "table": table_stage,
}
