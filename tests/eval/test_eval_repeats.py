# SPDX-License-Identifier: MIT
"""``dreamwarp eval``'s default repeats (docs/training.md#the-student): a student's or Dreamer's runs differ (camera
jitter per run, posterior draws), so they get STUDENT_REPEATS runs per clip; a teacher's runs are one run repeated."""

from __future__ import annotations

import json

from dreamwarp.cli import build_parser
from dreamwarp.eval import evaluate as ev
from dreamwarp.learn.runners.student import StudentRunConfig


def test_default_repeats_follow_the_checkpoint_kind(tmp_path, monkeypatch):
    assert ev.default_repeats("student") == ev.default_repeats("dreamer") == ev.STUDENT_REPEATS == 8
    assert ev.default_repeats("policy") == ev.TEACHER_REPEATS == 1
    assert build_parser().parse_args(["eval", "r"]).repeats is None  # resolved per kind, not fixed by the flag
    assert build_parser().parse_args(["eval", "r", "--repeats", "3"]).repeats == 3
    # evaluate_checkpoint hands the kind's default to the evaluation, and an explicit value wins
    run = tmp_path / "student"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"teachers": [], "algorithm": {}}))  # a student run's kind
    seen = []
    monkeypatch.setattr(ev, "load_student", lambda path, device: (object(), object(), StudentRunConfig()))
    monkeypatch.setattr(ev, "StudentAdapter", lambda policy, model: "adapter")
    monkeypatch.setattr(ev, "evaluate_policy",
                        lambda policy, cfg, repeats, worlds: seen.append(repeats) or ev.EvalReport([], {}, 0, repeats=repeats))
    assert ev.evaluate_checkpoint(str(run / "model_000001.pt")).repeats == 8
    assert ev.evaluate_checkpoint(str(run / "model_000001.pt"), repeats=2).repeats == 2
    assert seen == [8, 2]

