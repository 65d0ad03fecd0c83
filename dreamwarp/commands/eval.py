# SPDX-License-Identifier: MIT
"""``dreamwarp eval CHECKPOINT``: Succ / Time / E_r / E_o per clip, per object and overall (docs/task.md#evaluation).

A teacher or generalist checkpoint is evaluated on its ``teacher`` observation; a student checkpoint (train-student)
through its world model and camera (docs/student.md#evaluation): deterministic mu_S, the filter reset at each clip's start, a
camera jitter of its own per (clip, repeat). The run kind comes from the config.json beside the checkpoint.

``--solver NAME`` evaluates the checkpoint under its run's Newton solver and under NAME (dreamwarp/sim/solvers.py;
the same clips, repeats, seed, PD gains and time steps: :mod:`dreamwarp.eval.cross_solver`), prints both tables and
their differences and writes clips_<solver>.csv for each and summary.json with both and the deltas
(docs/task.md#cross-solver-evaluation)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from dreamwarp.commands._args import (
    absolute,
    assets_near,
    check_in_path,
    check_out_dir,
    device,
    emit,
    positive_float,
    positive_int,
)
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
from dreamwarp.errors import UserError

if TYPE_CHECKING:
    from dreamwarp.eval.cross_solver import CrossSolverReport


def solver_name(text: str) -> str:
    """A row of the solver table (dreamwarp.sim.solvers.SOLVERS); an argparse error naming the choices."""
    from dreamwarp.sim.solvers import SOLVERS

    if text not in SOLVERS:
        raise argparse.ArgumentTypeError(f"unknown solver {text!r}; choose one of {', '.join(SOLVERS)}")
    return text


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate a teacher or student checkpoint: success, time, E_r, E_o (paper layout)")
    p.add_argument("checkpoint", nargs="?", help="model_<iteration>.pt of a train-teacher / train-generalist / train-student run "
                                      "(config.json beside it), or the run folder (its newest)")
    p.add_argument("--policy", default=None, metavar="POLICY.onnx",
                   help="evaluate an exported ONNX policy instead (dreamwarp export --format onnx): onnxruntime in the "
                        "loop, the env from the run config it carries (docs/deployment.md)")
    p.add_argument("--data", default=None, help="clips to evaluate on (default: the run's data)")
    p.add_argument("--assets", default=None)
    p.add_argument("--object", dest="object_name", default=None)
    p.add_argument("--device", default="cpu", type=device)
    p.add_argument("--mass-scale", type=positive_float, default=1.0, help="object mass x K (stress test: 2, 5)")
    p.add_argument("--repeats", type=positive_int, default=None,
                   help="runs per clip; the best is kept (students: each with its own camera jitter; default: 8 for "
                        "a student or Dreamer run, whose runs differ, 1 for a teacher, whose runs are the same; "
                        "docs/training.md#the-student)")
    p.add_argument("--out", default=None, help="folder for per-clip CSV and summary JSON (default: beside the checkpoint)")
    p.add_argument("--segments", choices=("whole", "still"), default=None,
                   help="evaluate on whole clips or their still phases (default: as the run was trained)")
    p.add_argument("--scene", default=None, help="USD stage of one world to evaluate in (default: the run's scene)")
    p.add_argument("--reference", choices=("mocap", "retarget"), default=None,
                   help="the clips E_r / E_o are measured against: mocap (--data or the run's data) or retarget "
                        "(--reference-data, else a student run's own, made from its teachers into RUN/reference/ "
                        "when absent); default: a student run's reference, mocap for a teacher")
    p.add_argument("--reference-data", default=None,
                   help="retargeted clips: a dreamwarp retarget --out folder or InterMimic's OMOMO_retarget set; "
                        "implies --reference retarget")
    p.add_argument("--solver", type=solver_name, default=None, metavar="NAME",
                   help="also evaluate under this Newton solver (mujoco_warp, mujoco_cpu, steel, xpbd) and print both "
                        "tables and their differences (default: only the run's own solver)")
    p.add_argument("--worlds", type=positive_int, default=None, metavar="K",
                   help="worlds per env (default: every clip x repeat at once, or as many as the solver simulates: "
                        "mujoco_cpu one, the runs one after another)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.eval.evaluate import evaluate_checkpoint
    from dreamwarp.eval.tables import format_table, write_clip_csv, write_json

    if (args.checkpoint is None) == (args.policy is None):
        raise UserError("eval takes a checkpoint or --policy POLICY.onnx (one of them)")
    if args.policy is not None:
        ckpt = check_in_path(args.policy, "--policy", kind="file")
        if ckpt.suffix != ".onnx":
            raise UserError(f"--policy {ckpt}: expected an .onnx file of dreamwarp export --format onnx")
    else:
        ckpt = resolve_policy_checkpoint(args.checkpoint, kinds=("policy", "student", "dreamer"))
    default = f"eval_{ckpt.stem}_mass{args.mass_scale:g}" if args.solver is None else \
        f"cross_solver_{ckpt.stem}_{args.solver}_mass{args.mass_scale:g}"  # not eval_*: `dreamwarp table` reads those
    out = Path(args.out) if args.out else ckpt.parent / default
    check_out_dir(out)  # before the evaluation runs, not after
    if args.data is not None:
        check_in_path(args.data, "--data")
    if args.scene is not None:
        check_in_path(args.scene, "--scene", kind="file")
    if args.reference_data is not None:
        check_in_path(args.reference_data, "--reference-data")
    settings = {"data": absolute(args.data), "assets": assets_near(args.assets, args.data), "device": args.device,
                "mass_scale": args.mass_scale, "repeats": args.repeats, "object_name": args.object_name,
                "segments": args.segments, "scene": absolute(args.scene), "reference": args.reference,
                "reference_data": absolute(args.reference_data)}
    if args.solver is not None:
        from dreamwarp.eval.cross_solver import evaluate_cross_solver

        cross = evaluate_cross_solver(str(ckpt), args.solver, worlds=args.worlds, **settings)
        if cross.other is not None:
            return _write_cross(args, ckpt, out, cross)
        emit(f"--solver {args.solver} is the run's own solver: one evaluation")
        rep = cross.trained
    else:
        rep = evaluate_checkpoint(str(ckpt), worlds=args.worlds, **settings)
    out.mkdir(parents=True, exist_ok=True)
    write_clip_csv(rep.results, out / "clips.csv")
    meta = {"checkpoint": str(ckpt.resolve()), "mass_scale": args.mass_scale, "repeats": rep.repeats, "env_steps": rep.env_steps,
            **rep.reference, "solver": rep.physics["solver"], "physics": rep.physics}
    summary = write_json(rep.rows, rep.results, out / "summary.json", meta)
    if args.json:
        emit(summary.read_text().rstrip("\n"))
    else:
        emit(format_table(rep.rows, title=f"{ckpt} (object mass x{args.mass_scale:g})"))
        emit(f"per-clip results: {out / 'clips.csv'}")
    return 0


def _write_cross(args: argparse.Namespace, ckpt: Path, out: Path, cross: CrossSolverReport) -> int:
    """Both tables and their differences: clips_<solver>.csv each, summary.json (tables.write_cross_json), printed."""
    from dreamwarp.eval.tables import (
        format_delta_table,
        format_table,
        write_clip_csv,
        write_cross_json,
    )

    a, b = cross.solvers
    out.mkdir(parents=True, exist_ok=True)
    csvs = {s: write_clip_csv(r.results, out / f"clips_{s}.csv") for s, r in ((a, cross.trained), (b, cross.other))}
    meta = {"checkpoint": str(ckpt.resolve()), "mass_scale": args.mass_scale, "repeats": cross.trained.repeats,
            "trained_solver": a, "solver": b, **cross.trained.reference,
            "env_steps": {a: cross.trained.env_steps, b: cross.other.env_steps},
            "physics": {a: cross.trained.physics, b: cross.other.physics}}
    summary = write_cross_json({a: (cross.trained.rows, cross.trained.results), b: (cross.other.rows, cross.other.results)},
                               cross.deltas, out / "summary.json", meta)
    if args.json:
        emit(summary.read_text().rstrip("\n"))
        return 0
    p = cross.trained.physics
    where = (f"object mass x{args.mass_scale:g}, {cross.trained.repeats} repeat(s), control dt {p['control_dt']:.4f} s, "
             f"{p['substeps']} substeps, the same PD gains")
    emit(format_table(cross.trained.rows, title=f"{ckpt} under {a} (trained; {where})"))
    emit(format_table(cross.other.rows, title=f"under {b} ({cross.other.physics['worlds']} world(s) per env)"))
    emit(format_delta_table(cross.deltas, {k: r.clips for k, r in cross.trained.rows.items()},
                            title=f"{b} minus {a}"))
    emit(f"per-clip results: {csvs[a]}, {csvs[b]}; summary: {out / 'summary.json'}")
    return 0
