# SPDX-License-Identifier: MIT
"""``dreamwarp table``: hand-written evaluation JSONs of hand-made run folders give a hand-computed table in the paper's
layout, missing and under-budget rows marked; the CSV carries the same numbers; bad inputs are one clear error."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from dreamwarp.cli import main
from dreamwarp.errors import UserError
from dreamwarp.eval.paper_table import (
    PAPER_ROWS,
    PaperBudget,
    dataset_name,
    paper_table,
)

OMOMO = "/data/omomo"
ROWS = {"student:gpu-1k": ("DreamMimic", "DAgger+RL (PCG)"), "no-latent": ("without multi-step latent distill.",
                                                                          "DAgger+RL"),
        "rech-only": ("RecH-only WM", "DAgger+RL"), "teacher:gpu": ("InterMimic teacher", "teacher")}


def _summary(succ, time, e_r, e_o, clips=51) -> dict:
    return {"clips": clips, "success_rate": succ, "time": time, "duration_s": time / 30, "e_r_cm": e_r, "e_o_cm": e_o,
            "successful": [], "failed": []}


def _eval(folder: Path, checkpoint: Path | None, mass: float, all_row: dict, **meta) -> Path:
    folder.mkdir(parents=True)
    m = {"mass_scale": mass, "repeats": 1, "env_steps": 1000, **meta}
    if checkpoint is not None:
        m["checkpoint"] = str(checkpoint)
    doc = {"meta": m, "summary": {"box": all_row, "all": all_row}, "clips": []}
    (folder / "summary.json").write_text(json.dumps(doc))
    return folder / "summary.json"


def _student(root: Path, name: str, preset: str, num_envs: int, horizon: int = 16) -> Path:
    run = root / name
    run.mkdir()
    cfg = {"preset": preset, "teachers": ["/t/model_000001.pt"], "num_envs": num_envs, "data": OMOMO,
           "algorithm": {"ppo": {"horizon": horizon}}}
    (run / "config.json").write_text(json.dumps(cfg))
    return run


@pytest.fixture
def runs(tmp_path: Path) -> dict[str, Path]:
    # DreamMimic at the paper's budget: 100,000 iterations x 1024 envs x 16 steps; mass x1 and x5
    dm = _student(tmp_path, "dm", "gpu-1k", 1024)
    _eval(dm / "eval_model_100000_mass1", dm / "model_100000.pt", 1.0, _summary(92.2, 184.18, 5.43, 8.8))
    _eval(dm / "eval_model_100000_mass5", dm / "model_100000.pt", 5.0, _summary(41.2, 120.29, 8.1, None))
    # an older checkpoint's evaluation at mass x1 is superseded by the newer one
    _eval(dm / "eval_model_050000_mass1", dm / "model_050000.pt", 1.0, _summary(1.0, 2.0, 3.0, 4.0))
    # the tiny latent ablation: 16 iterations x 3 envs x 16 steps = 768 env-steps, far under budget
    nl = _student(tmp_path, "nl", "tiny/no-latent", 3)
    _eval(nl / "eval_model_000016_mass1", nl / "model_000016.pt", 1.0, _summary(10.0, 30.5, 12.26, 20.0))
    # a teacher evaluated into a folder of its own (eval --out), at the paper's budget (4096 x 32 x 100,000)
    te = tmp_path / "teacher"
    te.mkdir()
    (te / "config.json").write_text(json.dumps({"preset": "gpu", "ppo": {"horizon": 32}, "num_envs": 4096,
                                                "data": OMOMO}))
    ev = _eval(tmp_path / "elsewhere" / "t_eval", te / "model_100000.pt", 1.0, _summary(100.0, 190.51, 9.4, 6.8))
    # a run without evaluations, and a run of a preset no paper row knows
    ro = _student(tmp_path, "ro", "rech-only", 1024)
    my = _student(tmp_path, "my", "mystery", 8)
    _eval(my / "eval_model_000002_mass2", my / "model_000002.pt", 2.0, _summary(0.0, 12.0, 30.0, 40.0))
    return {"dm": dm, "nl": nl, "teacher_eval": ev, "ro": ro, "my": my}


def test_table_equals_the_hand_computed_one(runs):
    t = paper_table([runs["dm"], runs["nl"], runs["teacher_eval"], runs["ro"], runs["my"]], rows=ROWS)
    assert t.column_names() == ["OMOMO", "OMOMO mass x2", "OMOMO mass x5"]
    assert len(t.rows) == len(PAPER_ROWS) + 1  # every paper row once (each has at most one run here), then "my"
    by = {(r.method, r.distill): r for r in t.rows}
    dm = by["DreamMimic", "DAgger+RL (PCG)"]
    assert (dm.run, dm.status, dm.env_steps, dm.budget) == ("dm", "ok", 100_000 * 1024 * 16, 100_000 * 1024 * 16)
    nl = by["without multi-step latent distill.", "DAgger+RL"]
    assert (nl.run, nl.status, nl.env_steps) == ("nl", "under budget", 16 * 3 * 16)
    assert by["RecH-only WM", "DAgger+RL"].status == "missing" and by["RecH-only WM", "DAgger+RL"].run == "ro"
    assert by["ViT + policy", "DAgger+RL"].status == "missing" and by["ViT + policy", "DAgger+RL"].run == ""
    teacher = by["InterMimic teacher", "teacher"]
    assert (teacher.run, teacher.status, teacher.env_steps) == ("teacher", "ok", 100_000 * 4096 * 32)
    assert t.rows[-1].method == "my" and t.rows[-1].status == "under budget" and t.rows[-1].section == "ours"
    assert t.rows[0].method == "InterMimic teacher" and t.rows[len(PAPER_ROWS) - 1].method == "DreamMimic"

    md = t.to_markdown().splitlines()
    assert md[0] == "| method | distill | run | OMOMO | OMOMO mass x2 | OMOMO mass x5 | env-steps | status |"
    assert "| DreamMimic | DAgger+RL (PCG) | dm | 92.2 / 184.18 / 5.4 / 8.8 | – | 41.2 / 120.29 / 8.1 / - | 1.64e+09 " \
           "| ok |" in md
    # 768 / 1.6384e9 = 4.69e-05 %; 2 x 8 x 16 = 256 env-steps: 1.56e-05 %
    assert "| without multi-step latent distill. † | DAgger+RL | nl | 10.0 / 30.50 / 12.3 / 20.0 | – | – | 768 | " \
           "under budget (4.7e-05 % of 1.64e+09) |" in md
    assert "| RecH-only WM ∅ | DAgger+RL | ro | missing | missing | missing | – | missing |" in md
    assert "| ViT + policy ∅ | DAgger+RL | – | missing | missing | missing | – | missing |" in md
    assert "| my † | DAgger+RL | my | – | 0.0 / 12.00 / 30.0 / 40.0 | – | 256 | under budget (1.6e-05 % of 1.64e+09) |" in md

    rows = list(csv.DictReader(io.StringIO(t.to_csv())))
    d = next(r for r in rows if r["run"] == "dm")
    assert (d["status"], d["env_steps"], d["paper_env_steps"]) == ("ok", "1638400000", "1638400000")
    assert [float(d[f"OMOMO {k}"]) for k in ("succ", "time", "e_r_cm", "e_o_cm")] == [92.2, 184.18, 5.43, 8.8]
    assert d["OMOMO mass x5 e_o_cm"] == "" and d["OMOMO mass x2 succ"] == "" and d["OMOMO clips"] == "51"
    assert next(r for r in rows if r["method"] == "ViT + policy")["status"] == "missing"


def test_the_papers_numbers_beside_the_runs(runs):
    t = paper_table([runs["dm"]], rows=ROWS, paper_rows=False, with_paper=True)
    assert t.column_names() == ["OMOMO", "OMOMO mass x2", "OMOMO mass x5", "BEHAVE", "BEHAVE mass x2", "BEHAVE mass x5"]
    md = t.to_markdown().splitlines()
    i = md.index("| *DreamMimic* | DAgger+RL (PCG) | *paper* | *92.2 / 184.18 / 5.4 / 8.8* | – | "
                 "*41.2 / 120.29 / 8.1 / 14.8* | *72.7 / 289.53 / 10.2 / 13.3* | *63.6 / 268.42 / 13.2 / 15.1* | – | – "
                 "| paper |")  # DreamMimic Tables I and II
    assert md[i + 1].startswith("| DreamMimic | DAgger+RL (PCG) | dm | 92.2 / 184.18 / 5.4 / 8.8 |")
    rows = list(csv.DictReader(io.StringIO(t.to_csv())))
    assert [r["run"] for r in rows] == ["paper", "dm"]
    assert float(rows[0]["BEHAVE mass x2 time"]) == 268.42 and rows[0]["OMOMO mass x2 succ"] == ""


def test_only_given_rows_budget_and_datasets(runs, tmp_path):
    t = paper_table([runs["nl"]], rows=ROWS, paper_rows=False, budget=PaperBudget(student_env_steps=768))
    assert [(r.method, r.status) for r in t.rows] == [("without multi-step latent distill.", "ok")]  # 768 >= 768
    assert t.column_names() == ["OMOMO", "OMOMO mass x2", "OMOMO mass x5"]
    assert dataset_name(None) == "embedded" and dataset_name("/x/BEHAVE/seq") == "BEHAVE"
    assert dataset_name("/x/omomo_largebox") == "OMOMO" and dataset_name("/x/mine") == "mine"
    # a pipeline's evaluations (no checkpoint, no config.json): one row per policy, budget unknown
    pipe = tmp_path / "pipe"
    (pipe / "eval").mkdir(parents=True)
    for name in ("teacher", "zero"):
        doc = {"meta": {"policy": name, "env_steps": 10}, "summary": {"all": _summary(50.0, 10.0, 1.0, 2.0)}}
        (pipe / "eval" / f"{name}.json").write_text(json.dumps(doc))
    # eval's meta names the clips scored against; a student scored against the MoCap (not the paper's retargeted
    # reference) is a row of its own, marked, in the same dataset columns
    rt = tmp_path / "rt"
    (rt / "config.json").parent.mkdir()
    (rt / "config.json").write_text((runs["nl"] / "config.json").read_text())
    _eval(rt / "eval_a", rt / "model_000016.pt", 1.0, _summary(1.0, 2.0, 3.0, 4.0), reference="mocap",
          clips="/d/BEHAVE")
    _eval(rt / "eval_b", rt / "model_000016.pt", 1.0, _summary(1.0, 2.0, 3.0, 4.0), reference="retarget",
          clips="/r/ret")
    t = paper_table([rt], rows=ROWS, paper_rows=False, masses=(1.0,))
    assert t.column_names() == ["OMOMO", "BEHAVE"]  # the paper's dataset order
    assert [(r.run, r.reference, sorted(r.cells)) for r in t.rows] == [("rt", "retarget", [("OMOMO", 1.0)]),
                                                                      ("rt [vs MoCap]", "mocap", [("BEHAVE", 1.0)])]
    t = paper_table([pipe], rows=ROWS, paper_rows=False)
    assert [(r.method, r.run, r.status) for r in t.rows] == [("InterMimic teacher", "pipe/teacher", "budget unknown"),
                                                             ("pipe/zero", "pipe/zero", "budget unknown")]
    assert t.column_names() == ["embedded", "embedded mass x2", "embedded mass x5"]
    with pytest.raises(UserError, match="no such run folder"):
        paper_table([tmp_path / "nope"], rows=ROWS)
    (tmp_path / "bad.json").write_text('{"meta": {}}')
    with pytest.raises(UserError, match="bad.json: not an evaluation summary"):
        paper_table([tmp_path / "bad.json"], rows=ROWS)
    # a run without evaluations alone: no result columns, a well-formed table
    md = paper_table([runs["ro"]], rows=ROWS, paper_rows=False).to_markdown().splitlines()
    assert md[:3] == ["| method | distill | run | env-steps | status |", "|---|---|---|---:|---|",
                      "| RecH-only WM ∅ | DAgger+RL | ro | – | missing |"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="neither a run folder"):
        paper_table([tmp_path / "empty"], rows=ROWS)


def test_table_command_and_the_registry_rows(runs, tmp_path, capsys):
    md, cs = tmp_path / "out" / "t.md", tmp_path / "out" / "t.csv"
    assert main(["table", str(runs["dm"]), str(runs["nl"]), "--out", str(md), "--csv", str(cs)]) == 0
    text = md.read_text()
    # the registry (train/presets.py) places the tiny ablation in its paper row
    assert "| without multi-step latent distill. † | DAgger+RL | nl |" in text
    assert "| DreamMimic | DAgger+RL (PCG) | dm |" in text
    assert sum(1 for _ in csv.reader(cs.open())) == 1 + len(PAPER_ROWS)
    out = capsys.readouterr()
    assert f"wrote {md}" in out.err and out.out == ""  # stdout carries only a table
    assert main(["table", str(runs["nl"]), "--only-given"]) == 0
    out = capsys.readouterr().out
    assert out.count("| nl |") == 1 and "ViT" not in out
    assert main(["table", str(tmp_path / "nope")]) == 2
    assert "no such run folder" in capsys.readouterr().err
    assert main(["table", str(runs["nl"]), "--csv", str(tmp_path / "t.txt")]) == 2
    assert "ending in .csv" in capsys.readouterr().err


def test_a_dreamer_run_is_placed_in_the_single_stage_dreamer_row():
    """A train-dreamer run's config.json (no teacher, an imagination actor-critic) is the 'Dreamer (single-stage)', RL
    row of Table I, and its env-steps per iteration are envs x the loop's horizon."""
    from dreamwarp.config_io import config_to_dict
    from dreamwarp.eval import paper_table as pt
    from dreamwarp.learn.runners.dreamer import DreamerRunConfig

    cfg = config_to_dict(DreamerRunConfig.from_preset("tiny"))
    assert pt._kind(cfg) == "dreamer"
    assert pt._row_of("dreamer", "tiny", "run", {}) == ("Dreamer (single-stage)", "RL")
    assert pt._env_steps_per_iteration(cfg, "dreamer") == cfg["num_envs"] * cfg["algorithm"]["horizon"]


def test_rows_scored_against_another_reference_than_the_papers_are_marked(tmp_path):
    """The paper scores students against the teachers' retarget and its teacher against the MoCap: those cells are
    unmarked; a student scored against the MoCap or a teacher against a retarget gets its own, marked row (Markdown
    and CSV), in the same OMOMO column; a summary without meta.reference is left unmarked."""
    from dreamwarp.eval.paper_table import reference_label

    st = _student(tmp_path, "st", "gpu-1k", 1024)
    _eval(st / "eval_ret", st / "model_100000.pt", 1.0, _summary(90.0, 180.0, 5.0, 9.0), reference="retarget",
          clips="/x/omomo_retarget")
    _eval(st / "eval_moc", st / "model_100000.pt", 1.0, _summary(80.0, 170.0, 7.0, 10.0), reference="mocap",
          clips=OMOMO)
    te = tmp_path / "te"
    te.mkdir()
    (te / "config.json").write_text(json.dumps({"preset": "gpu", "ppo": {"horizon": 32}, "num_envs": 4096, "data": OMOMO}))
    _eval(te / "eval_ret", te / "model_100000.pt", 1.0, _summary(99.0, 190.0, 1.0, 2.0), reference="retarget",
          clips="/x/omomo_retarget")
    _eval(te / "eval_moc", te / "model_100000.pt", 1.0, _summary(100.0, 190.0, 9.4, 6.8), reference="mocap", clips=OMOMO)
    t = paper_table([st, te], rows=ROWS, paper_rows=False, masses=(1.0,))
    got = {r.run: (r.method, r.reference, r.cells[("OMOMO", 1.0)].success_rate) for r in t.rows}
    assert got == {"st": ("DreamMimic", "retarget", 90.0), "st [vs MoCap]": ("DreamMimic", "mocap", 80.0),
                   "te": ("InterMimic teacher", "mocap", 100.0), "te [vs retarget]": ("InterMimic teacher", "retarget", 99.0)}
    assert [r.run for r in t.rows] == ["st", "st [vs MoCap]", "te", "te [vs retarget]"]  # the paper's reference first
    assert t.column_names() == ["OMOMO"]
    md = t.to_markdown()
    assert "| DreamMimic | DAgger+RL (PCG) | st [vs MoCap] | 80.0 / 170.00 / 7.0 / 10.0 |" in md
    rows = {r["run"]: r for r in csv.DictReader(io.StringIO(t.to_csv()))}
    assert rows["st"]["reference"] == "retarget" and rows["te [vs retarget]"]["reference"] == "retarget"
    assert reference_label("x", "student", None) == "x" and reference_label("x", None, "retarget") == "x [vs retarget]"
    (te / "eval_bad").mkdir()
    (te / "eval_bad" / "summary.json").write_text(json.dumps({"meta": {"reference": "teacher"},
                                                               "summary": {"all": _summary(1.0, 1.0, 1.0, 1.0)}}))
    with pytest.raises(UserError, match="neither of"):
        paper_table([te], rows=ROWS)
