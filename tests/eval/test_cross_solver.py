# SPDX-License-Identifier: MIT
"""Cross-solver evaluation (docs/task.md#cross-solver-evaluation): ``dreamwarp eval CKPT --solver NAME``.

The slow tests evaluate the session's tiny teacher (1 PPO iteration, mujoco_warp) on two of its embedded clips
under mujoco_warp and mujoco_cpu (one world: the runs go one after another) and check the written differences
against the two per-clip CSVs, summarised here independently of dreamwarp.eval.metrics; that the second table
comes from a second simulation is checked on the solver objects the envs held (class, MuJoCo C or Warp, steps
taken), not on the config's label."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import subprocess
from pathlib import Path

import pytest

from dreamwarp.cli import main
from dreamwarp.errors import UserError
from dreamwarp.eval.cross_solver import DELTA_FIELDS, check_same_physics, row_deltas
from dreamwarp.eval.evaluate import eval_worlds, evaluate_checkpoint
from dreamwarp.eval.metrics import SummaryRow
from dreamwarp.eval.tables import format_delta_table

DIFFERENT_ENGINES_CM = 1e-3  # the same solver, one world at a time vs batched, agrees within this (below)


def run_cli(capsys, *args: str) -> subprocess.CompletedProcess:
    """The CLI's ``main`` in this process: exit status (argparse's SystemExit too), stdout, stderr."""
    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 2
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), code, out, err)


def error_lines(proc: subprocess.CompletedProcess) -> list[str]:
    return [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith("Warp CUDA warning")]


# --------------------------------------------------------------------------- without a simulator
def test_eval_worlds_follow_the_solver_table():
    assert eval_worlds("mujoco_warp", 8) == 8
    assert eval_worlds("mujoco_cpu", 8) == 1  # one world: the runs one after another
    assert eval_worlds("mujoco_warp", 8, 3) == 3 and eval_worlds("mujoco_warp", 2, 5) == 2
    assert eval_worlds("mujoco_cpu", 8, 1) == 1
    with pytest.raises(UserError, match=r"--worlds 2: solver 'mujoco_cpu'.*at most 1"):
        eval_worlds("mujoco_cpu", 8, 2)
    with pytest.raises(ValueError, match="unknown solver 'physx'; choose one of mujoco_warp, mujoco_cpu"):
        eval_worlds("physx", 8)


def _row(clips: int, succ: float, time: float, e_r: float, e_o: float) -> SummaryRow:
    return SummaryRow(clips, succ, time, time / 30.0, e_r, e_o)


def test_row_deltas_are_the_other_minus_the_trained_and_nan_stays_nan():
    a = {"box": _row(2, 50.0, 100.0, 5.0, float("nan")), "all": _row(2, 50.0, 100.0, 5.0, float("nan"))}
    b = {"box": _row(2, 0.0, 40.5, 7.25, 3.0), "all": _row(2, 0.0, 40.5, 7.25, 3.0)}
    d = row_deltas(a, b)
    assert list(d) == ["box", "all"] and set(d["box"]) == set(DELTA_FIELDS)
    assert d["all"]["success_rate"] == -50.0 and d["all"]["time"] == -59.5 and d["all"]["e_r_cm"] == 2.25
    assert math.isnan(d["all"]["e_o_cm"])
    with pytest.raises(ValueError, match="row 'box': 2 clips under one solver, 3 under the other"):
        row_deltas(a, {**b, "box": _row(3, 0.0, 1.0, 1.0, 1.0)})


def test_the_delta_table_signs_every_difference():
    d = {"box": {"success_rate": -50.0, "time": 1.25, "e_r_cm": -4e-6, "e_o_cm": float("nan")}}
    text = format_delta_table(d, {"box": 2}, title="steel minus mujoco_warp")
    assert text.splitlines()[0] == "### steel minus mujoco_warp"
    assert "| box | 2 | -50.0 | +1.25 | +0.0 | - |" in text.splitlines()


def test_different_physics_besides_the_solver_is_refused():
    a = {"solver": "mujoco_warp", "control_dt": 1 / 30, "substeps": 4, "pd_kp_sum": 10.0, "worlds": 4}
    check_same_physics(a, {**a, "solver": "steel", "worlds": 1})  # solver and worlds per env may differ
    with pytest.raises(RuntimeError, match=r"substeps: 4 vs 2"):
        check_same_physics(a, {**a, "solver": "steel", "substeps": 2})


def test_an_unknown_solver_is_one_usage_error_line(capsys):
    proc = run_cli(capsys, "eval", "no_such_run", "--solver", "physx")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = error_lines(proc)
    assert len(lines) == 1 and lines[0].startswith("error: dreamwarp eval: argument --solver: unknown solver 'physx'")
    assert "mujoco_warp, mujoco_cpu, steel, xpbd" in lines[0]
    proc = run_cli(capsys, "view", "no_such_run", "--solver", "physx")
    assert proc.returncode == 2 and len(error_lines(proc)) == 1 and "unknown solver 'physx'" in proc.stderr


@pytest.mark.slow
def test_the_one_world_batches_get_the_batched_envs_camera_jitter():
    """A student's runs one world at a time see the camera jitter their world has in the batched env."""
    import torch

    from dreamwarp.data.dataset import load_clips
    from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
    from dreamwarp.eval.evaluate import _batched_jitter

    env = HoiEnv(HoiEnvConfig(num_envs=3, object_name="box", camera=True, seed=5), load_clips(None).clips)
    offset, pitch = _batched_jitter(env.camera, 3, 5)
    torch.testing.assert_close(offset, env.camera.jitter_offset)
    torch.testing.assert_close(pitch, env.camera.jitter_pitch)
    assert float(pitch.abs().min()) > 0 and len(set(pitch.tolist())) == 3  # drawn, one per world


# --------------------------------------------------------------------------- the tiny teacher
@pytest.fixture(scope="module")
def two_clips(tmp_path_factory) -> Path:
    """Two of the embedded box clips as a clip folder (the eval's --data)."""
    from dreamwarp.data.dataset import load_clips

    d = tmp_path_factory.mktemp("two_clips")
    for c in [c for c in load_clips(None).clips if c.object_name == "box"][:2]:
        c.save(d / f"{c.name}.pt")
    return d


@pytest.fixture(scope="module")
def cross_eval(tiny_teacher_run, two_clips, tmp_path_factory) -> dict:
    """The CLI's cross-solver eval, with what really simulated recorded on the way (not the config's label): for
    every evaluated env, in order, its solver object's class, whether it is MuJoCo C (``use_mujoco_cpu``) and how
    many steps that solver object took."""
    import newton

    import dreamwarp.eval.evaluate as evaluate_mod

    out = tmp_path_factory.mktemp("cross") / "ev"
    ckpt = tiny_teacher_run / "model_000001.pt"
    printed = io.StringIO()
    steps: dict[int, int] = {}
    built: list[dict] = []
    real_step, real_settings = newton.solvers.SolverMuJoCo.step, evaluate_mod.physics_settings

    def counting_step(self, *args, **kw):
        steps[id(self)] = steps.get(id(self), 0) + 1
        return real_step(self, *args, **kw)

    def recording_settings(env):  # called once per evaluation, on the env it simulated
        solver = env.sim.solver
        built.append({"class": type(solver).__name__, "cpu": bool(getattr(solver, "use_mujoco_cpu", False)),
                      "steps": steps.get(id(solver), 0), "worlds": env.sim.num_worlds})
        return real_settings(env)

    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(printed):  # emit writes to sys.stdout
        mp.setattr(newton.solvers.SolverMuJoCo, "step", counting_step)
        mp.setattr(evaluate_mod, "physics_settings", recording_settings)
        code = main(["eval", str(ckpt), "--data", str(two_clips), "--solver", "mujoco_cpu", "--out", str(out)])
    return {"code": code, "out": out, "ckpt": ckpt, "data": two_clips, "text": printed.getvalue(), "built": built}


@pytest.mark.slow
def test_cross_solver_eval_really_simulates_under_both_solvers(cross_eval):
    """The other solver's table comes from a second simulation: its env held MuJoCo C's solver object, which
    stepped, and its per-clip trajectories are not the trained solver's."""
    assert cross_eval["code"] == 0
    warp, cpu = cross_eval["built"]
    assert warp["class"] == cpu["class"] == "SolverMuJoCo"
    assert not warp["cpu"] and cpu["cpu"] and (warp["worlds"], cpu["worlds"]) == (2, 1)
    out = cross_eval["out"]
    rows = {s: list(csv.DictReader((out / f"clips_{s}.csv").open())) for s in ("mujoco_warp", "mujoco_cpu")}
    # every control step is `substeps` solver steps; MuJoCo C ran the two clips one after another in its one world
    substeps = json.loads((out / "summary.json").read_text())["meta"]["physics"]["mujoco_cpu"]["substeps"]
    for side, s in (("mujoco_warp", warp), ("mujoco_cpu", cpu)):
        longest = max(int(r["steps"]) for r in rows[side])
        total = sum(int(r["steps"]) for r in rows[side])
        assert (longest if side == "mujoco_warp" else total) * substeps <= s["steps"], (side, s)
    # two engines' float paths: the same clips, visibly different errors (a copied table would be identical)
    diff = [abs(float(a[k]) - float(b[k])) for a, b in zip(rows["mujoco_warp"], rows["mujoco_cpu"])
            for k in ("human_error_cm", "object_error_cm") if not math.isnan(float(a[k]) + float(b[k]))]
    assert diff and max(diff) > DIFFERENT_ENGINES_CM, diff


def _summary_from_csv(path: Path) -> dict[str, dict[str, float]]:
    """Succ (%), Time, E_r, E_o per object and ``all`` from a per-clip CSV (NaN errors skipped), written out here."""
    rows = [r for r in csv.DictReader(path.open()) if int(r["runs"]) > 0]
    groups = {o: [r for r in rows if r["object_name"] == o] for o in sorted({r["object_name"] for r in rows})}
    groups["all"] = rows

    def mean(xs: list[float]) -> float:
        xs = [x for x in xs if not math.isnan(x)]
        return sum(xs) / len(xs) if xs else float("nan")

    return {k: {"success_rate": 100.0 * sum(r["success"] == "True" for r in g) / len(g),
                "time": sum(int(r["steps"]) for r in g) / len(g),
                "e_r_cm": mean([float(r["human_error_cm"]) for r in g]),
                "e_o_cm": mean([float(r["object_error_cm"]) for r in g])} for k, g in groups.items()}


@pytest.mark.slow
def test_cross_solver_eval_writes_both_tables_and_their_differences(cross_eval, capsys):
    assert cross_eval["code"] == 0
    out = cross_eval["out"]
    doc = json.loads((out / "summary.json").read_text())
    meta = doc["meta"]
    assert meta["trained_solver"] == "mujoco_warp" and meta["solver"] == "mujoco_cpu"
    assert list(doc["solvers"]) == ["mujoco_warp", "mujoco_cpu"]
    warp, cpu = meta["physics"]["mujoco_warp"], meta["physics"]["mujoco_cpu"]
    assert warp["worlds"] == 2 and cpu["worlds"] == 1  # MuJoCo C: one world, the two clips one after another
    for k in ("control_dt", "substeps", "physics_dt", "pd_kp_sum", "pd_kd_sum", "pd_dofs", "robot"):
        assert warp[k] == cpu[k], k
    assert warp["pd_dofs"] == 153 and warp["control_dt"] == pytest.approx(1 / 30) and warp["substeps"] == 4
    a, b = _summary_from_csv(out / "clips_mujoco_warp.csv"), _summary_from_csv(out / "clips_mujoco_cpu.csv")
    names = lambda p: [r["name"] for r in csv.DictReader(p.open())]
    assert names(out / "clips_mujoco_warp.csv") == names(out / "clips_mujoco_cpu.csv") and len(names(out / "clips_mujoco_cpu.csv")) == 2
    assert list(doc["delta"]) == list(a) == ["box", "all"]
    for row in a:
        for f in DELTA_FIELDS:
            want = b[row][f] - a[row][f]
            got = doc["delta"][row][f]
            assert (got is None) if math.isnan(want) else got == pytest.approx(want, abs=1e-4), (row, f)
            assert doc["solvers"]["mujoco_cpu"]["summary"][row][f] == pytest.approx(b[row][f], abs=1e-4, nan_ok=True)
    for clip in doc["solvers"]["mujoco_cpu"]["clips"]:
        assert clip["runs"] == 1 and 0 < clip["steps"] <= clip["length"]


@pytest.mark.slow
def test_cross_solver_tables_print(cross_eval):
    """The printed form: both tables, then the differences, whose rows are summary.json's deltas."""
    text = cross_eval["text"]
    i, j, k = text.index("under mujoco_warp (trained"), text.index("under mujoco_cpu (1 world(s) per env)"), \
        text.index("mujoco_cpu minus mujoco_warp")
    assert i < j < k and "dSucc (pp)" in text[k:] and text.count("| **all** |") == 3
    doc = json.loads((cross_eval["out"] / "summary.json").read_text())
    assert f"summary: {cross_eval['out'] / 'summary.json'}" in text
    all_row = [c.strip() for c in text[k:].split("| **all** |")[1].splitlines()[0].split("|")]  # clips, dSucc, dTime, dE_r, dE_o
    for cell, field, places in zip(all_row[1:5], DELTA_FIELDS, (1, 2, 1, 1)):
        want = doc["delta"]["all"][field]
        assert cell == "-" if want is None else float(cell) == pytest.approx(want, abs=0.6 * 10 ** -places), field


@pytest.mark.slow
def test_one_world_after_another_equals_the_batched_evaluation(cross_eval):
    """The sequential path (worlds=1) under the trained solver scores what the batched env scored: same steps,
    errors within float noise."""
    rep = evaluate_checkpoint(str(cross_eval["ckpt"]), data=str(cross_eval["data"]), worlds=1)
    assert rep.physics["worlds"] == 1 and rep.physics["solver"] == "mujoco_warp"
    batched = list(csv.DictReader((cross_eval["out"] / "clips_mujoco_warp.csv").open()))
    assert [r.name for r in rep.results] == [r["name"] for r in batched]
    for r, s in zip(rep.results, batched):
        assert r.steps == int(s["steps"]) and r.runs == 1
        assert r.human_error_cm == pytest.approx(float(s["human_error_cm"]), abs=1e-3)  # one env for both runs; without set_clips' restore_fresh_state 1.2e-2 cm off
        assert r.object_error_cm == pytest.approx(float(s["object_error_cm"]), abs=1e-3)


@pytest.mark.slow
def test_too_many_worlds_for_the_solver_is_one_error_line(tiny_teacher_run, tmp_path, capsys):
    proc = run_cli(capsys, "eval", str(tiny_teacher_run), "--solver", "mujoco_cpu", "--worlds", "2",
                   "--out", str(tmp_path / "ev"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--worlds 2: solver 'mujoco_cpu'" in error_lines(proc)[-1] and "at most 1" in error_lines(proc)[-1]
    assert not (tmp_path / "ev").exists()
