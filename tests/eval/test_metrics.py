# SPDX-License-Identifier: MIT
"""Evaluation metrics (docs/task.md#evaluation) on hand-made trajectories with hand-computed values."""

import csv
import json
import math

import pytest
import torch

from dreamwarp.eval.metrics import EvalTracker, MetricsConfig, human_error, object_error, summarize
from dreamwarp.eval.tables import format_table, paper_cell, write_clip_csv, write_json


def _run(tracker: EvalTracker, env: int, n: int, clip: int, errors: list[tuple[float, float]]) -> None:
    """One episode of ``env``: records at progress 1..len(errors), then it ends."""
    mask = torch.zeros(n, dtype=torch.bool)
    mask[env] = True
    tracker.begin(mask, torch.full((n,), clip))
    for p, (h, o) in enumerate(errors, start=1):
        tracker.record(torch.full((n,), p), torch.full((n,), h), torch.full((n,), o))
    tracker.end(mask)


def test_per_step_errors():
    sim, ref = torch.zeros(2, 52, 3), torch.zeros(2, 52, 3)
    sim[1, 1:18, 0] = 0.21  # 17 of the 21 key bodies off by 21 cm
    assert human_error(sim, ref).tolist() == pytest.approx([0.0, 0.17])
    pts = torch.zeros(1, 4, 3)
    moved = pts.clone()
    moved[0, :2, 2] = 0.1
    assert object_error(moved, pts).item() == pytest.approx(0.05)


def test_best_run_errors_exclude_the_last_step_and_success_rules():
    lengths = torch.tensor([5, 4, 400])
    tr = EvalTracker(2, lengths)
    # clip 0 (L=5): reaches progress 4 = L - 1 -> success; errors over steps 1..3
    _run(tr, 0, 2, 0, [(0.1, 0.2), (0.2, 0.2), (0.3, 0.2), (9.0, 9.0)])
    # clip 1 (L=4): first run fails at 2, second reaches 3 = L - 1
    _run(tr, 1, 2, 1, [(0.5, 0.5), (9.0, 9.0)])
    _run(tr, 1, 2, 1, [(0.04, 0.06), (0.02, 0.02), (9.0, 9.0)])
    res = tr.results(["a", "b", "c"], ["box", "box", "chair"])
    a, b, c = res
    assert (a.steps, a.success, a.runs) == (4, True, 1)
    assert a.human_error_cm == pytest.approx(20.0) and a.object_error_cm == pytest.approx(20.0)
    assert (b.steps, b.success, b.runs) == (3, True, 2)
    assert b.human_error_cm == pytest.approx(3.0) and b.object_error_cm == pytest.approx(4.0)
    assert c.runs == 0 and not c.success
    # DreamMimic rule: threshold min(L - 1, 299)
    dm = MetricsConfig(success_rule="dreammimic")
    assert dm.success_threshold(400) == 299 and dm.success_threshold(100) == 99
    assert MetricsConfig().success_threshold(400) == 399


def test_ties_go_to_the_smaller_error_within_and_across_calls():
    tr = EvalTracker(3, torch.tensor([50]))
    mask = torch.ones(3, dtype=torch.bool)
    tr.begin(mask, torch.zeros(3, dtype=torch.long))
    errs = [torch.tensor([0.3, 0.1, 0.2]), torch.tensor([0.3, 0.1, 0.2]), torch.tensor([0.3, 0.1, 0.2])]
    for p, e in enumerate(errs, start=1):
        tr.record(torch.tensor([p, p, min(p, 2)]), e, torch.zeros(3))
    tr.end(mask)  # env 2 stopped recording at progress 2 (3 records but the clock says 2) -> fewer steps
    r = tr.results(["x"], ["o"])[0]
    assert r.steps == 3 and r.human_error_cm == pytest.approx(10.0) and r.runs == 3
    # a later run with the same steps but a larger error does not replace it; more steps does
    _run(tr, 0, 3, 0, [(0.05, 0.0), (0.05, 0.0), (0.5, 0.5)])
    assert tr.results(["x"], ["o"])[0].human_error_cm == pytest.approx(5.0)
    _run(tr, 0, 3, 0, [(0.2, 0.0), (0.2, 0.0), (0.2, 0.0), (0.2, 0.0)])
    r = tr.results(["x"], ["o"])[0]
    assert r.steps == 4 and r.human_error_cm == pytest.approx(20.0) and r.runs == 5


def test_records_without_an_episode_are_ignored_and_no_step_gives_nan():
    tr = EvalTracker(1, torch.tensor([10]))
    tr.record(torch.tensor([3]), torch.tensor([1.0]), torch.tensor([1.0]))  # no begin(): ignored
    _run(tr, 0, 1, 0, [(0.4, 0.4)])  # ends at step 1: no step in 1 .. 0
    r = tr.results(["x"], ["o"])[0]
    assert r.steps == 1 and math.isnan(r.human_error_cm) and r.runs == 1


def test_summary_table_and_files(tmp_path):
    tr = EvalTracker(1, torch.tensor([4, 4, 4]))
    _run(tr, 0, 1, 0, [(0.1, 0.2), (0.1, 0.2), (0.1, 0.2)])  # success, 10 / 20 cm
    _run(tr, 0, 1, 1, [(0.3, 0.4), (0.5, 0.6)])  # fails at 2: errors over step 1 only
    _run(tr, 0, 1, 2, [(0.2, 0.1), (0.2, 0.1), (0.2, 0.1)])  # success
    res = tr.results(["box_0", "box_1", "chair_0"], ["box", "box", "chair"])
    rows = summarize(res)
    assert list(rows) == ["box", "chair", "all"]
    box, allr = rows["box"], rows["all"]
    assert box.clips == 2 and box.success_rate == pytest.approx(50.0) and box.time == pytest.approx(2.5)
    assert box.e_r_cm == pytest.approx(20.0) and box.e_o_cm == pytest.approx(30.0)
    assert box.successful == ["box_0"] and box.failed == ["box_1"]
    assert allr.success_rate == pytest.approx(200 / 3) and allr.time == pytest.approx(8 / 3)
    assert allr.e_r_cm == pytest.approx(20.0) and allr.e_o_cm == pytest.approx(70 / 3) and allr.duration_s == pytest.approx(8 / 90)
    assert paper_cell(box) == "50.0 / 2.50 / 20.0 / 30.0"
    table = format_table(rows, "OMOMO")
    assert "| **all** | 3 | 66.7 | 2.67 | 20.0 | 23.3 |" in table
    rows_csv = list(csv.DictReader(open(write_clip_csv(res, tmp_path / "clips.csv"))))
    assert rows_csv[1]["name"] == "box_1" and rows_csv[1]["success"] == "False" and float(rows_csv[1]["steps"]) == 2
    data = json.loads(write_json(rows, res, tmp_path / "eval.json", meta={"solver": "mujoco"}).read_text())
    assert data["summary"]["all"]["clips"] == 3 and data["meta"]["solver"] == "mujoco"
    assert data["clips"][2]["object_name"] == "chair"
