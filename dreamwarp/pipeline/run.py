# SPDX-License-Identifier: MIT
"""Running the pipeline: every stage in order, its status in RUN/pipeline.json, resumable.

:func:`run_pipeline` refuses a folder that already holds a pipeline run unless ``resume`` (continue it: finished
stages are skipped unless their output is gone (then they run again, with the stages after them:
:func:`redo_lost_outputs`), the stage that stopped continues with its own resume, at the iteration it saved) or
``overwrite`` (move it aside to ``RUN.old-<UTC time>``). A resume must be asked for with the run's own settings;
only :data:`~dreamwarp.pipeline.stages.RESUMABLE` ones (device, budgets) may change.

A stage that reaches its time budget saves and counts as done (``hit_budget``); the next stage continues from its
output. A stage that raises is recorded as failed (its error in pipeline.json) and the error propagates; a
training stage stopped by SIGINT / SIGTERM is recorded as interrupted and :class:`PipelineInterrupted` raised.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dreamwarp.config_io import config_to_dict
from dreamwarp.errors import UserError
from dreamwarp.pipeline import stages as st
from dreamwarp.pipeline.presets import (
    BASELINES,
    STAGES,
    PipelinePreset,
    get_preset,
    stage_budgets,
)
from dreamwarp.pipeline.state import STATE_NAME, PipelineState

log = logging.getLogger(__name__)


class PipelineInterrupted(RuntimeError):
    """A signal stopped a training stage (it saved); ``--resume`` continues there."""

    def __init__(self, stage: str, signal_name: str) -> None:
        super().__init__(f"{signal_name}: the pipeline stopped in stage {stage} (saved); continue with --resume")
        self.stage, self.signal_name = stage, signal_name


def settings_of(cfg: st.PipelineConfig, preset: PipelinePreset) -> dict[str, Any]:
    """What pipeline.json stores as the run's settings: the config and the preset's stage sizes."""
    return json.loads(json.dumps({"config": config_to_dict(cfg), "preset": config_to_dict(preset)}))


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in _differences(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else k)]
    return [] if a == b else [f"{prefix}: {b!r} (the run has {a!r})"]


def check_resume(saved: dict[str, Any], given: dict[str, Any], where: Path) -> None:
    strip = lambda s: {"config": {k: v for k, v in s["config"].items() if k not in st.RESUMABLE}, "preset": s["preset"]}
    diffs = _differences(strip(saved), strip(given))
    if diffs:
        raise UserError(f"--resume continues {where} with its own settings and cannot change {'; '.join(diffs[:5])}: drop "
                        f"those options, or start a new run (another --out, or --overwrite)")


def resumed_config(out: str | Path, given: dict[str, Any]) -> st.PipelineConfig:
    """The config a ``--resume`` of the pipeline run in ``out`` continues with: the one its pipeline.json holds, with
    the settings the caller ``given`` (PipelineConfig field -> value; the options passed, None = not passed) in place,
    so options left out take the saved values. A given setting that differs from the saved one and is not
    :data:`~dreamwarp.pipeline.stages.RESUMABLE` is refused later by :func:`check_resume`."""
    from dreamwarp.config_io import config_from_dict

    path = Path(out).expanduser().absolute()
    saved = PipelineState.load(path).settings.get("config", {})
    given = json.loads(json.dumps(config_to_dict({k: v for k, v in given.items() if v is not None})))
    return config_from_dict(st.PipelineConfig, saved | given, where=path / STATE_NAME)


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:500] if text else ''}"


# each stage's folder (or file) in the run folder, and what in it shows the stage's output is there
STAGE_OUTPUTS = {"teacher": (st.TEACHER_DIR, None), "rollouts": (st.ROLLOUTS_DIR, "header.json"),
                 "world_model": (st.WM_DIR, "checkpoint.pt"), "student": (st.STUDENT_DIR, None),
                 "eval": (st.EVAL_DIR, None), "table": (st.TABLE_NAME, None)}


def lost_output(stage: str, rec: Any, run: Path) -> Path | None:
    """The output of a finished stage that is gone from ``run`` (its checkpoint file, its folder, or the file in it
    that makes it usable), or None when it is there."""
    if rec.status != "done":
        return None
    name, inside = STAGE_OUTPUTS[stage]
    for p in (Path(rec.checkpoint) if rec.checkpoint else None, run / name, run / name / inside if inside else None):
        if p is not None and not p.exists():
            return p
    return None


def rebase_old_paths(state: PipelineState, run: Path) -> None:
    """A pipeline.json written before its paths were relative holds absolute ones, of the folder it was written in:
    a path outside ``run`` whose stage folder part (``.../teacher/model_8.pt``) exists in ``run`` is taken from ``run``
    (a copied or moved run folder resumes from its own files), with a warning naming both."""
    for stage, rec in state.stages.items():
        if rec.checkpoint is None:
            continue
        p, name = Path(rec.checkpoint), STAGE_OUTPUTS[stage][0]
        if not p.is_absolute() or p == run or run in p.parents or name not in p.parts:
            continue
        k = len(p.parts) - 1 - p.parts[::-1].index(name)  # the last "teacher" (etc.) of the path
        mine = run.joinpath(*p.parts[k:])
        if mine.exists():
            log.warning("%s: stage %s names %s of another folder; using this run's %s", state.path, stage, p, mine)
            rec.checkpoint = str(mine)


def redo_lost_outputs(state: PipelineState, run: Path) -> str | None:
    """A resume: the first finished stage whose output is gone runs again, and so does every stage after it (they
    were made from it). Their records start afresh and what is left of their folders is moved aside to
    ``<name>.old-<UTC time>`` (nothing is deleted); said on stderr. Returns that stage, or None."""
    for i, stage in enumerate(STAGES):
        lost = lost_output(stage, state.stages[stage], run)
        if lost is None:
            continue
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        moved = []
        for later in STAGES[i:]:
            path = run / STAGE_OUTPUTS[later][0]
            if path.exists():
                aside = path.with_name(f"{path.name}.old-{stamp}")
                shutil.move(str(path), str(aside))
                moved.append(aside.name)
            state.stages[later] = type(state.stages[later])()
        tqdm.write(f"--resume: stage {stage} finished but its output {lost} is gone: running it again"
                   + (f" and the {len(STAGES) - i - 1} stage(s) after it" if i < len(STAGES) - 1 else "")
                   + (f" (moved aside: {', '.join(moved)})" if moved else ""), file=sys.stderr)
        return stage
    return None


def run_pipeline(cfg: st.PipelineConfig, out: str | Path, *, resume: bool = False, overwrite: bool = False,
                 preset: PipelinePreset | None = None, progress: bool = True) -> PipelineState:
    """Run (or continue) every stage of the pipeline in ``out``; returns the final state (pipeline.json's content).
    ``preset``: the stage sizes (default: ``cfg.preset``'s)."""
    # absolute and normalised: the stages name each other's outputs by it (their configs store them relative to their
    # own folder, run_settings.stored_paths, and read them back normalised)
    out = Path(os.path.normpath(Path(out).expanduser().absolute()))
    preset = preset or get_preset(cfg.preset)
    bad = [b for b in cfg.baselines if b not in BASELINES]
    if bad:
        raise UserError(f"--baselines {', '.join(bad)}: unknown (choose from {', '.join(BASELINES)})")
    budgets = stage_budgets(preset, cfg.budget_minutes, cfg.stage_minutes)
    settings = settings_of(cfg, preset)
    state_file = out / STATE_NAME
    if resume and overwrite:
        raise UserError("--resume and --overwrite exclude each other")
    if resume:
        state = PipelineState.load(out)
        check_resume(state.settings, settings, out)
        state.settings = settings  # the resumable settings as given now
        rebase_old_paths(state, out)
        redo_lost_outputs(state, out)
    else:
        if state_file.exists() or (out.is_dir() and any(out.iterdir())):
            if not overwrite:
                raise UserError(f"{out}: already holds {'a pipeline run' if state_file.exists() else 'files'}: --resume "
                                "continues it, --overwrite moves it aside, or choose another --out")
            aside = out.with_name(f"{out.name}.old-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}")
            shutil.move(str(out), str(aside))
            log.warning("moved the old run %s aside to %s", out, aside)
        out.mkdir(parents=True, exist_ok=True)
        state = PipelineState.new(out, settings)
    state.save()
    ctx = st.PipelineContext(out, cfg, preset, state.stages, progress=progress)
    todo = [s for s in STAGES if state.stages[s].status != "done"]
    with tqdm(total=len(STAGES), initial=len(STAGES) - len(todo), unit="stage", desc="pipeline", disable=not progress,
              dynamic_ncols=True, position=0) as bar:
        for stage in todo:
            rec = state.stages[stage]
            budget = budgets.get(stage)
            remaining = None if budget is None else max(budget - rec.wall_s, 1.0)  # at least one iteration
            again = rec.attempts > 0
            bar.set_description(f"pipeline: {stage}")
            tqdm.write(f"[{STAGES.index(stage) + 1}/{len(STAGES)}] {stage}"
                       + (f" (resumed, attempt {rec.attempts + 1})" if again else "")
                       + (f", budget {remaining / 60:.1f} min" if remaining is not None else ""), file=sys.stderr)
            state.start(stage, budget)
            t0 = time.perf_counter()
            try:
                outcome = st.STAGE_FUNCTIONS[stage](ctx, again, remaining)
            except KeyboardInterrupt as e:
                state.end(stage, "interrupted", time.perf_counter() - t0, error=_one_line(e) or "KeyboardInterrupt")
                raise
            except BaseException as e:
                state.end(stage, "failed", time.perf_counter() - t0, error=_one_line(e))
                raise
            rec.checkpoint, rec.env_steps, rec.metrics, rec.hit_budget = (outcome.checkpoint, outcome.env_steps,
                                                                          outcome.metrics, outcome.hit_budget)
            if outcome.interrupted is not None:
                state.end(stage, "interrupted", time.perf_counter() - t0, error=f"stopped by {outcome.interrupted}")
                raise PipelineInterrupted(stage, outcome.interrupted)
            if outcome.checkpoint is None and stage in ("teacher", "student"):
                state.end(stage, "failed", time.perf_counter() - t0, error="no checkpoint was written")
                raise RuntimeError(f"pipeline stage {stage}: no checkpoint was written in {out / stage}")
            state.end(stage, "done", time.perf_counter() - t0)
            log.info("stage %s done in %.1f s (%d env-steps)%s", stage, rec.wall_s, rec.env_steps,
                     "; stopped at its time budget" if rec.hit_budget else "")
            bar.update(1)
    return state


def summary_lines(state: PipelineState) -> list[str]:
    """One line per stage: status, wall time, env-steps, output."""
    out = []
    for s, r in state.stages.items():
        extra = " (time budget reached)" if r.hit_budget else ""
        out.append(f"{s:<12} {r.status:<11} {r.wall_s:8.1f} s {r.env_steps:>10,d} env-steps  {r.checkpoint or '-'}{extra}")
    return out

