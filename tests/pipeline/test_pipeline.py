# SPDX-License-Identifier: MIT
"""dreamwarp pipeline: budgets, pipeline.json, the table, resume of a failed stage (fake stages, fast) and the whole
recipe on a very small configuration through the real stages, interrupted in the student stage and resumed."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import sys

import pytest

from dreamwarp.cli import main
from dreamwarp.config_io import config_to_dict
from dreamwarp.errors import UserError
from dreamwarp.eval.metrics import SummaryRow
from dreamwarp.eval.tables import write_json
from dreamwarp.learn.algorithms.ppo import PPOConfig
from dreamwarp.learn.runners.checkpoint import checkpoints
from dreamwarp.learn.runners.metrics_sink import read_metrics
from dreamwarp.learn.runners.teacher_presets import PRESETS as TEACHER_PRESETS
from dreamwarp.pipeline import (
    STAGES,
    PipelineConfig,
    PipelineInterrupted,
    PipelineState,
    get_preset,
    run_pipeline,
    stage_budgets,
)
from dreamwarp.pipeline import stages as st
from dreamwarp.pipeline.run import STAGE_OUTPUTS
from dreamwarp.pipeline.table import run_table


# ------------------------------------------------------------------ budgets, presets
def test_budget_split_by_the_preset_shares_and_per_stage_overrides():
    tiny = get_preset("tiny")
    b = stage_budgets(tiny, 20.0)
    assert b == {"teacher": pytest.approx(20 * 60 * 0.4), "world_model": pytest.approx(20 * 60 * 0.1),
                 "student": pytest.approx(20 * 60 * 0.35)}
    assert stage_budgets(tiny, None)["teacher"] == pytest.approx(tiny.default_budget_minutes * 60 * 0.4)
    assert stage_budgets(tiny, 20.0, {"student": 2.0})["student"] == 120.0
    assert stage_budgets(get_preset("gpu-1k"), None) == {"teacher": None, "world_model": None, "student": None}
    with pytest.raises(ValueError, match="eval"):
        stage_budgets(tiny, 10.0, {"eval": 1.0})
    with pytest.raises(ValueError, match="sum to at most 1"):
        tiny.replace(budget_shares={"teacher": 0.8, "student": 0.5})
    with pytest.raises(KeyError, match="gpu-1k"):
        get_preset("huge")


# ------------------------------------------------------------------ orchestration with fake stages
@pytest.fixture
def fake_stages(monkeypatch):
    """Every stage replaced by a fake that records (stage, resume, budget) and writes a marker; ``fail`` names a
    stage that raises once."""
    calls: list[tuple[str, bool, float | None]] = []
    fail = {"stage": None}

    def make(name):
        def fn(ctx, resume, budget):
            calls.append((name, resume, budget))
            if fail["stage"] == name:
                fail["stage"] = None
                raise RuntimeError(f"{name} exploded\nsecond line")
            folder, inside = STAGE_OUTPUTS[name]  # the stage's output, as the real stage leaves it
            if name == "table":
                (ctx.run / folder).write_text("x")
            else:
                (ctx.run / folder).mkdir(exist_ok=True)
                if inside is not None:
                    (ctx.run / folder / inside).write_text("x")
            return st.StageOutcome(str(ctx.run / folder), 10 * (STAGES.index(name) + 1), {"stage": name},
                                   hit_budget=name == "teacher")
        return fn

    for name in STAGES:
        monkeypatch.setitem(st.STAGE_FUNCTIONS, name, make(name))
    return calls, fail


def test_a_failed_stage_is_recorded_and_resume_redoes_only_it_and_the_rest(fake_stages, tmp_path):
    calls, fail = fake_stages
    out = tmp_path / "run"
    cfg = PipelineConfig(object_name="box", budget_minutes=10.0)
    fail["stage"] = "student"
    with pytest.raises(RuntimeError, match="student exploded"):
        run_pipeline(cfg, out, progress=False)
    state = PipelineState.load(out)
    status = {s: r.status for s, r in state.stages.items()}
    assert status == {"teacher": "done", "rollouts": "done", "world_model": "done", "student": "failed", "eval": "pending",
                      "table": "pending"}
    assert state.stages["student"].error == "RuntimeError: student exploded"
    assert state.stages["teacher"].hit_budget and state.stages["teacher"].env_steps == 10
    assert state.stages["world_model"].checkpoint == str(out / "world_model")
    assert [c[0] for c in calls] == ["teacher", "rollouts", "world_model", "student"]
    assert calls[0][2] == pytest.approx(10 * 60 * 0.4) and calls[1][2] is None  # budgets of the training stages only
    with pytest.raises(UserError, match="already holds a pipeline run"):
        run_pipeline(cfg, out, progress=False)
    with pytest.raises(UserError, match="object_name"):
        run_pipeline(dataclasses.replace(cfg, object_name="chair"), out, resume=True, progress=False)
    calls.clear()
    state = run_pipeline(dataclasses.replace(cfg, device="cpu", budget_minutes=20.0), out, resume=True, progress=False)
    assert [(c[0], c[1]) for c in calls] == [("student", True), ("eval", False), ("table", False)]  # the student resumes
    assert all(r.status == "done" for r in state.stages.values())
    assert state.stages["student"].attempts == 2 and state.stages["teacher"].attempts == 1
    saved = json.loads((out / "pipeline.json").read_text())
    assert saved["settings"]["config"]["budget_minutes"] == 20.0 and saved["stages"]["table"]["env_steps"] == 60
    assert state.stages["student"].finished is not None and state.stages["student"].error is None
    # --overwrite starts over, the old run moved aside
    calls.clear()
    run_pipeline(cfg, out, overwrite=True, progress=False)
    assert [c[0] for c in calls] == list(STAGES) and len(list(tmp_path.glob("run.old-*"))) == 1


def test_a_signal_in_a_training_stage_stops_the_pipeline_and_resume_continues_it(fake_stages, tmp_path, monkeypatch):
    calls, _ = fake_stages
    out = tmp_path / "run"
    fake_teacher = st.STAGE_FUNCTIONS["teacher"]

    def signalled(ctx, resume, budget):  # a runner that saved and stopped on SIGTERM returns interrupted="SIGTERM"
        return dataclasses.replace(fake_teacher(ctx, resume, budget), interrupted="SIGTERM")

    monkeypatch.setitem(st.STAGE_FUNCTIONS, "teacher", signalled)
    with pytest.raises(PipelineInterrupted, match="SIGTERM.*teacher.*--resume"):
        run_pipeline(PipelineConfig(object_name="box"), out, progress=False)
    rec = PipelineState.load(out).stages["teacher"]
    assert (rec.status, rec.error, rec.checkpoint) == ("interrupted", "stopped by SIGTERM", str(out / "teacher"))
    assert [c[0] for c in calls] == ["teacher"]  # nothing after the stopped stage
    monkeypatch.setitem(st.STAGE_FUNCTIONS, "teacher", fake_teacher)
    calls.clear()
    run_pipeline(PipelineConfig(object_name="box"), out, resume=True, progress=False)
    assert calls[0][:2] == ("teacher", True) and [c[0] for c in calls] == list(STAGES)


def test_a_stage_budget_left_over_after_a_failure_is_what_remains(fake_stages, tmp_path):
    calls, fail = fake_stages
    out = tmp_path / "run"
    cfg = PipelineConfig(object_name="box", stage_minutes={"teacher": 1.0})
    fail["stage"] = "teacher"
    with pytest.raises(RuntimeError):
        run_pipeline(cfg, out, progress=False)
    state = PipelineState.load(out)
    state.stages["teacher"].wall_s = 45.0  # as if it had run 45 s before it failed
    state.save()
    calls.clear()
    run_pipeline(cfg, out, resume=True, progress=False)
    assert calls[0] == ("teacher", True, pytest.approx(15.0))


# ------------------------------------------------------------------ resumes through the command line (fake stages)
def _pipeline(*args: str, capsys) -> tuple[int, str]:
    capsys.readouterr()
    code = main(["pipeline", *args])
    return code, capsys.readouterr().err


def test_resume_reruns_a_finished_stage_whose_output_is_gone_and_the_stages_after_it(fake_stages, tmp_path, capsys):
    calls, _ = fake_stages
    out = tmp_path / "run"
    assert _pipeline("--out", str(out), "--object", "box", capsys=capsys)[0] == 0
    (out / "student" / "mine.txt").write_text("kept")
    import shutil

    shutil.rmtree(out / "world_model")  # a finished stage's output, gone
    calls.clear()
    code, err = _pipeline("--out", str(out), "--resume", capsys=capsys)
    assert code == 0, err
    assert [c[0] for c in calls] == ["world_model", "student", "eval", "table"]  # not the teacher, not the rollouts
    assert not any(resume for _, resume, _ in calls)  # started afresh, not resumed from what is gone
    line = next(ln for ln in err.splitlines() if ln.startswith("--resume: stage world_model"))
    assert f"its output {out / 'world_model'} is gone: running it again and the 3 stage(s) after it" in line
    aside = list(tmp_path.glob("run/student.old-*"))
    assert len(aside) == 1 and (aside[0] / "mine.txt").read_text() == "kept"  # moved aside, not deleted
    state = PipelineState.load(out)
    assert all(r.status == "done" for r in state.stages.values()) and state.stages["world_model"].attempts == 1
    calls.clear()
    assert _pipeline("--out", str(out), "--resume", capsys=capsys)[0] == 0 and calls == []  # nothing left to do


def test_pipeline_json_paths_are_relative_so_a_copied_run_resumes_from_its_own_files(fake_stages, tmp_path, capsys):
    calls, fail = fake_stages
    out, copy = tmp_path / "run", tmp_path / "copy"
    fail["stage"] = "student"
    assert _pipeline("--out", str(out), "--object", "box", capsys=capsys)[0] == 1
    saved = json.loads((out / "pipeline.json").read_text())
    assert saved["stages"]["teacher"]["checkpoint"] == "teacher" and saved["stages"]["world_model"]["checkpoint"] == "world_model"
    import shutil

    shutil.copytree(out, copy)
    seen = []
    student = st.STAGE_FUNCTIONS["student"]

    def records(ctx, resume, budget):
        seen.append((ctx.records["teacher"].checkpoint, ctx.records["world_model"].checkpoint))
        return student(ctx, resume, budget)

    st.STAGE_FUNCTIONS["student"] = records
    assert _pipeline("--out", str(copy), "--resume", capsys=capsys)[0] == 0
    assert seen == [(str(copy / "teacher"), str(copy / "world_model"))]  # the copy's, not the original's
    # a record written before relative paths (absolute ones) still loads as it was ...
    saved["stages"]["teacher"]["checkpoint"] = str(out / "teacher")
    (out / "pipeline.json").write_text(json.dumps(saved))
    assert PipelineState.load(out).stages["teacher"].checkpoint == str(out / "teacher")
    # ... and a copy of such a run resumes from its own files, not the original's
    old = tmp_path / "old"
    shutil.copytree(out, old)
    state = json.loads((old / "pipeline.json").read_text())
    for s in ("teacher", "rollouts", "world_model"):
        state["stages"][s]["checkpoint"] = str(out / s)
    state["stages"]["student"] |= {"status": "failed", "checkpoint": None}
    (old / "pipeline.json").write_text(json.dumps(state))
    seen.clear()
    assert _pipeline("--out", str(old), "--resume", capsys=capsys)[0] == 0
    assert seen == [(str(old / "teacher"), str(old / "world_model"))]


def test_stage_configs_name_the_pipeline_folders_files_relative_to_their_run(tmp_path, caplog):
    """A stage config inside a pipeline folder (student/config.json) stores the other stages' outputs relative to its
    run folder and reads them back as this folder's files; an absolute path of the folder it was copied from (gone, or
    another pipeline folder) is taken from this one, warned; paths outside the folder and standalone runs as given."""
    from dreamwarp.learn.runners.checkpoint import CheckpointError
    from dreamwarp.learn.runners.run_settings import (
        PIPELINE_RECORD,
        check_checkpoint_config,
        resolved_paths,
        stored_paths,
    )
    from dreamwarp.learn.runners.student import StudentRunConfig
    from dreamwarp.pipeline.state import STATE_NAME

    assert PIPELINE_RECORD == STATE_NAME

    def pipeline_folder(root):
        (root / "teacher").mkdir(parents=True)
        (root / "teacher" / "model_000008.pt").write_text("x")
        (root / "world_model").mkdir()
        (root / "student" / "reference").mkdir(parents=True)  # a --reference retarget student's, made in its run
        (root / STATE_NAME).write_text("{}")
        return root / "student"

    orig, copy = tmp_path / "orig", tmp_path / "copy"
    run, mine = pipeline_folder(orig), pipeline_folder(copy)
    data = tmp_path / "clips"
    data.mkdir()
    cfg = StudentRunConfig(teachers=[str(orig / "teacher" / "model_000008.pt")], world_model=str(orig / "world_model"),
                           data=str(data), reference="retarget", reference_data=str(run / "reference"))
    stored = stored_paths(cfg, run)
    assert (stored.teachers, stored.world_model, stored.data, stored.reference_data) == (
        ["../teacher/model_000008.pt"], "../world_model", str(data), "reference")
    d = config_to_dict(stored)
    back = resolved_paths(d, mine)  # read in the copy: the copy's files
    assert (back["teachers"], back["world_model"], back["data"], back["reference_data"]) == (
        [str(copy / "teacher" / "model_000008.pt")], str(copy / "world_model"), str(data), str(mine / "reference"))
    # written before relative paths: absolute ones of the original, a pipeline folder -> the copy's, warned once
    old = config_to_dict(cfg)
    with caplog.at_level(logging.WARNING, logger="dreamwarp.learn.runners.run_settings"):
        back = resolved_paths(old, mine, mine / "config.json")
        assert resolved_paths(old, mine, mine / "config.json") == back
    assert back["teachers"] == [str(copy / "teacher" / "model_000008.pt")] and back["world_model"] == str(copy / "world_model")
    assert back["data"] == str(data)  # outside any pipeline folder: as given
    warned = [r.getMessage() for r in caplog.records if "is of another folder" in r.getMessage()]
    assert back["reference_data"] == str(mine / "reference")
    assert len(warned) == 3 and all(m.startswith(f"{mine / 'config.json'}: ") for m in warned), warned
    # a path of an existing folder that is no pipeline run stays as it is; the original gone: the copy's
    (orig / STATE_NAME).unlink()
    assert resolved_paths(old, mine)["teachers"] == [str(orig / "teacher" / "model_000008.pt")]
    shutil.rmtree(orig)
    back = resolved_paths(old, mine)
    assert (back["teachers"], back["world_model"]) == ([str(copy / "teacher" / "model_000008.pt")], str(copy / "world_model"))
    # a checkpoint whose config predates relative paths agrees with the rewritten config.json (the same files) ...
    check_checkpoint_config({"config": old}, d, mine / "model_000002.pt", mine / "config.json")
    with pytest.raises(CheckpointError, match="teachers"):  # ... and one of another teacher does not
        check_checkpoint_config({"config": d | {"teachers": ["../teacher/model_000009.pt"]}}, d, mine / "model_000002.pt",
                                mine / "config.json")
    # a standalone run (no pipeline.json above it): stored and read as given, a relative path from the working dir
    alone = tmp_path / "alone" / "student"
    alone.mkdir(parents=True)
    assert stored_paths(cfg, alone) == cfg
    assert resolved_paths(d, alone) == d and resolved_paths(old, alone) == old


def test_resume_without_the_original_flags_takes_the_saved_ones(fake_stages, tmp_path, capsys):
    calls, fail = fake_stages
    out = tmp_path / "run"
    fail["stage"] = "eval"
    first = ["--out", str(out), "--object", "box", "--seed", "3", "--baselines", "zero", "--budget-minutes", "5"]
    assert _pipeline(*first, capsys=capsys)[0] == 1
    calls.clear()
    code, err = _pipeline("--out", str(out), "--resume", capsys=capsys)  # no --object, --seed, --baselines
    assert code == 0, err
    assert [c[0] for c in calls] == ["eval", "table"]
    cfg = json.loads((out / "pipeline.json").read_text())["settings"]["config"]
    assert (cfg["object_name"], cfg["seed"], cfg["baselines"], cfg["budget_minutes"]) == ("box", 3, ["zero"], 5.0)
    code, err = _pipeline("--out", str(out), "--resume", "--seed", "4", capsys=capsys)  # a given one must agree
    assert code == 2 and err.strip().splitlines()[-1].startswith("error: --resume continues") and "seed: 4" in err
    code, err = _pipeline("--out", str(tmp_path / "none"), "--resume", capsys=capsys)
    assert code == 2 and "pipeline.json: missing" in err and not (tmp_path / "none").exists()


@pytest.mark.slow
def test_ctrl_c_in_the_world_model_stage_stops_the_pipeline_and_resume_continues_it(fake_stages, tmp_path, monkeypatch,
                                                                                     capsys, one_torch_thread):
    import os
    import signal

    import dreamwarp.pipeline.run as pipeline_run
    from dreamwarp.learn.rollouts.synthetic import write_synthetic_rollouts
    from dreamwarp.learn.world_model.run import load_world_model
    from dreamwarp.learn.world_model.trainer import WMTrainer

    calls, _ = fake_stages

    def rollouts(ctx, resume, budget):  # the smallest rollouts the tiny world model trains on
        calls.append(("rollouts", resume, budget))
        write_synthetic_rollouts(ctx.run / "rollouts", steps=10, num_envs=2, prop_dim=12, action_dim=4,
                                 image_shape=(2, 16, 16), ig_dim=6)
        return st.StageOutcome(str(ctx.run / "rollouts"), 20, {})

    monkeypatch.setitem(st.STAGE_FUNCTIONS, "rollouts", rollouts)
    monkeypatch.setitem(st.STAGE_FUNCTIONS, "world_model", st.world_model_stage)  # the real stage
    tiny = get_preset("tiny").replace(wm_steps=4, wm_save_every=2, default_budget_minutes=None)
    monkeypatch.setattr(pipeline_run, "get_preset", lambda name: tiny)
    step, seen = WMTrainer.train_step, []

    def signalling(self, batch):  # Ctrl-C during the first step
        seen.append(1)
        out = step(self, batch)
        if len(seen) == 1:
            os.kill(os.getpid(), signal.SIGINT)
        return out

    monkeypatch.setattr(WMTrainer, "train_step", signalling)
    out = tmp_path / "run"
    code, err = _pipeline("--out", str(out), "--object", "box", capsys=capsys)
    assert code == 128 + signal.SIGINT, err
    assert "SIGINT: the pipeline stopped in stage world_model (saved); continue with --resume" in err
    assert [c[0] for c in calls] == ["teacher", "rollouts"] and len(seen) == 1  # stopped at once, nothing after it
    assert load_world_model(out / "world_model")[1]["step"] == 1
    assert PipelineState.load(out).stages["world_model"].status == "interrupted"
    monkeypatch.setattr(WMTrainer, "train_step", step)
    code, err = _pipeline("--out", str(out), "--resume", capsys=capsys)
    assert code == 0, err
    assert load_world_model(out / "world_model")[1]["step"] == 4
    assert all(r.status == "done" for r in PipelineState.load(out).stages.values())


# ------------------------------------------------------------------ table
def _row(clips, succ, time, er, eo):
    return SummaryRow(clips=clips, success_rate=succ, time=time, duration_s=time / 30, e_r_cm=er, e_o_cm=eo)


def test_the_table_has_a_row_per_policy_in_the_paper_layout(tmp_path):
    write_json({"box": _row(4, 50.0, 120.5, 5.25, 8.0), "all": _row(4, 50.0, 120.5, 5.25, 8.0)}, [], tmp_path / "eval" / "teacher.json")
    write_json({"box": _row(2, 0.0, 10.0, 30.0, float("nan")), "chair": _row(2, 100.0, 200.0, 4.0, 6.0),
                "all": _row(4, 50.0, 105.0, 17.0, 6.0)}, [], tmp_path / "eval" / "student.json")
    lines = run_table(tmp_path, ["teacher", "student"]).splitlines()
    rows = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| policy")]
    assert rows[0] == "| teacher (privileged) | box | 4 | 50.0 | 120.50 | 5.2 | 8.0 | 50.0 / 120.50 / 5.2 / 8.0 |"
    assert [r.split(" | ")[1] for r in rows[1:]] == ["box", "chair", "all"]
    assert rows[1].endswith("| 0.0 / 10.00 / 30.0 / - |")  # NaN (stored as null) shown as -
    with pytest.raises(UserError, match="zero.json"):
        run_table(tmp_path, ["teacher", "zero"])


# ------------------------------------------------------------------ the real stages
def _micro():
    """Every stage at its smallest: 2 envs x 4 steps x 1 iteration teacher, 2 x 12 recorded rows, 4 world-model
    steps, 2 student iterations of 2 envs x 4 steps."""
    return get_preset("tiny").replace(
        name="micro", teacher_envs=2, teacher_iterations=1,
        teacher_ppo=dataclasses.replace(TEACHER_PRESETS["tiny"].ppo, horizon=4, minibatch_size=8, mini_epochs=1),
        record_envs=2, record_steps=12, wm_steps=4, wm_save_every=2, student_envs=2, student_iterations=2,
        student_ppo=PPOConfig.student(horizon=4, minibatch_size=8, mini_epochs=1, learning_rate=1e-3),
        student_episode_length=12, default_budget_minutes=None)


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
def test_the_whole_pipeline_interrupted_in_the_student_stage_and_resumed(tmp_path, monkeypatch, one_torch_thread, capsys,
                                                                         caplog):
    """... and copies of the folder stopped in the student stage resume through the CLI from their own files (issue
    25): one with the original present (no file of it is opened), one whose student config.json names the original's
    files by absolute path, as runs written before relative paths did, with the original gone."""
    out, preset = tmp_path / "run", _micro()
    cfg = PipelineConfig(object_name="box", baselines=("untrained",))
    real_student = st.STAGE_FUNCTIONS["student"]

    def killed_after_one_iteration(ctx, resume, budget):  # the job dies after the student saved iteration 1
        real_student(dataclasses.replace(ctx, preset=ctx.preset.replace(student_iterations=1)), resume, budget)
        raise RuntimeError("killed at the wall-time limit")

    monkeypatch.setitem(st.STAGE_FUNCTIONS, "student", killed_after_one_iteration)
    with pytest.raises(RuntimeError, match="killed"):
        run_pipeline(cfg, out, preset=preset, progress=False)
    first = PipelineState.load(out)
    assert [first.stages[s].status for s in STAGES] == ["done", "done", "done", "failed", "pending", "pending"]
    teacher_ckpt = first.stages["teacher"].checkpoint
    mtime = (out / "teacher" / "model_000001.pt").stat().st_mtime_ns
    assert [p.name for p in checkpoints(out / "student")] == ["model_000001.pt"]
    copy, old = tmp_path / "copy", tmp_path / "old"  # copies of the stopped run, resumed below
    shutil.copytree(out, copy)
    shutil.copytree(out, old)
    stored = json.loads((out / "student" / "config.json").read_text())
    assert (stored["teachers"], stored["world_model"]) == (["../teacher/model_000001.pt"], "../world_model")
    (old / "student" / "config.json").write_text(json.dumps(
        stored | {"teachers": [str(out / "teacher" / "model_000001.pt")], "world_model": str(out / "world_model")}))

    monkeypatch.setitem(st.STAGE_FUNCTIONS, "student", real_student)
    state = run_pipeline(cfg, out, resume=True, preset=preset, progress=False)
    r = state.stages
    assert all(x.status == "done" for x in r.values())
    assert (r["teacher"].attempts, r["rollouts"].attempts, r["world_model"].attempts, r["student"].attempts) == (1, 1, 1, 2)
    assert (out / "teacher" / "model_000001.pt").stat().st_mtime_ns == mtime and r["teacher"].checkpoint == teacher_ckpt
    # the student continued at iteration 2 from its saved iteration 1 (metrics.jsonl holds each iteration once)
    assert r["student"].checkpoint == str(out / "student" / "model_000002.pt")
    assert [m["iteration"] for m in read_metrics(out / "student")] == [1, 2]
    assert r["student"].env_steps == 2 * 2 * 4 and r["teacher"].env_steps == 1 * 2 * 4 and r["rollouts"].env_steps == 24
    assert r["world_model"].metrics["step"] == 4 and (out / "world_model" / "checkpoint.pt").is_file()
    assert (out / "rollouts" / "header.json").is_file()
    for name in ("teacher", "student", "untrained"):
        doc = json.loads((out / "eval" / f"{name}.json").read_text())
        assert doc["summary"]["all"]["clips"] == 4 and r["eval"].metrics[name]["clips"] == 4  # the 4 box clips
    table = (out / "table.md").read_text()
    assert all(label in table for label in ("teacher (privileged)", "student (vision)", "untrained student"))
    saved = json.loads((out / "pipeline.json").read_text())
    assert set(saved["stages"]) == set(STAGES) and saved["stages"]["student"]["checkpoint"] == "student/model_000002.pt"

    # the student checkpoint in Rerun through the CLI: its world-model streams are there
    rrd = tmp_path / "s.rrd"
    assert main(["view", str(out / "student"), "--steps", "3", "--out", str(rrd)]) == 0
    assert "(student, solver mujoco_warp)" in capsys.readouterr().out  # view names the kind and the solver
    from dreamwarp.viz.rerun_log import read_rrd

    data = read_rrd(rrd)
    assert {"/world/env_0/predicted_object", "/camera/env_0/reconstructed_depth", "/plots/env_0/world_model"} <= set(data)

    # the copy through the CLI, the original present: it finishes from its own files and opens none of the original's
    import dreamwarp.pipeline.run as pipeline_run

    monkeypatch.setattr(pipeline_run, "get_preset", lambda name: preset)
    opened: list[str] = []
    watching = [True]
    sys.addaudithook(lambda ev, args: opened.append(str(args[0])) if ev == "open" and watching[0] else None)
    try:
        code, err = _pipeline("--out", str(copy), "--resume", capsys=capsys)
    finally:
        watching[0] = False
    assert code == 0, err
    assert not [f for f in opened if f.startswith(str(out) + os.sep)]
    assert any(f.startswith(str(copy / "teacher") + os.sep) for f in opened)  # the hook saw the copy's teacher read
    _assert_finished_from_its_own_files(copy, out)
    # the older copy, the original gone: its absolute paths are taken from the copy, with a warning naming them
    out.rename(tmp_path / "gone")
    with caplog.at_level(logging.WARNING, logger="dreamwarp.learn.runners.run_settings"):
        code, err = _pipeline("--out", str(old), "--resume", capsys=capsys)
    assert code == 0, err
    warned = [r.getMessage() for r in caplog.records if "is of another folder" in r.getMessage()]
    assert any(f"teachers {out / 'teacher' / 'model_000001.pt'} is of another folder (gone); using this pipeline "
               f"run's {old / 'teacher' / 'model_000001.pt'}" in m for m in warned), warned
    _assert_finished_from_its_own_files(old, out)


def _assert_finished_from_its_own_files(copy, original) -> None:
    """Every stage of the pipeline run in ``copy`` is done, the student continued at its saved iteration 1, and the
    configs that name other stages' outputs (pipeline.json, student/config.json) name the copy's, relative to it."""
    state = PipelineState.load(copy)
    assert all(r.status == "done" for r in state.stages.values()) and state.stages["student"].attempts == 2
    assert state.stages["student"].checkpoint == str(copy / "student" / "model_000002.pt")
    assert [m["iteration"] for m in read_metrics(copy / "student")] == [1, 2]
    stored = json.loads((copy / "student" / "config.json").read_text())
    assert (stored["teachers"], stored["world_model"]) == (["../teacher/model_000001.pt"], "../world_model")
    for f in (copy / "pipeline.json", copy / "student" / "config.json", *(copy / "eval").glob("*.json")):
        assert str(original) not in f.read_text(), f
    assert all(json.loads((copy / "eval" / f"{n}.json").read_text())["summary"]["all"]["clips"] == 4
               for n in ("teacher", "student", "untrained"))
