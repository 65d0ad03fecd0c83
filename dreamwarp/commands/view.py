# SPDX-License-Identifier: MIT
"""``dreamwarp view CHECKPOINT``: a teacher's or a student's rollout in Rerun (a .rrd file or a live viewer).

    dreamwarp view RUN/model_XXXXXX.pt [--clip NAME ...] [--steps K] [--auto-reset] [--num-envs N] [--solver NAME] [--out F.rrd | --spawn | --connect [URL] | --serve]

The simulated humanoid and object, the reference as a translucent ghost, contacts as colours, the interaction
graph's lines, the camera's depth and segmentation images, the reward terms and tracking errors per step,
episode ends with their reasons. A student checkpoint (train-student) acts through its world model's filter and
also shows the world model's predicted object pose beside the simulated one, its image reconstructions and its
prediction error. Without --auto-reset each env runs one clip from its first frame as
``dreamwarp eval`` does; with it, K steps (default 300) of training-style episodes with automatic resets.
``--solver NAME`` rolls the checkpoint out under another Newton solver (the same PD gains and time steps, as
``dreamwarp eval --solver``); the recording's ``/simulation`` text names the solver it ran.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from dreamwarp.commands._args import (
    absolute,
    assets_near,
    check_in_path,
    device,
    emit,
    positive_int,
)
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
from dreamwarp.commands._rerun_output import add_output_args, output_file, rerun_output
from dreamwarp.commands.eval import solver_name
from dreamwarp.errors import UserError

DEFAULT_OUT = "view.rrd"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="a teacher's or student's rollout in Rerun: sim vs reference ghost, contacts, IG, camera, "
                                     "rewards; a student's world-model predictions",
                       description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="model_<iteration>.pt of a teacher or student run (config.json beside it), or the run folder (its newest)")
    add_output_args(p, DEFAULT_OUT)
    p.add_argument("--clip", action="append", default=None, metavar="NAME",
                   help="roll out this clip (repeatable; one env each; default: the run's first clip)")
    p.add_argument("--steps", type=positive_int, default=None, metavar="K",
                   help="control steps (default: to the clip's end, at most 1000; 300 with --auto-reset)")
    p.add_argument("--auto-reset", action="store_true",
                   help="training-style episodes (the run's RSI) with automatic resets for K steps, instead of each clip from frame 0")
    p.add_argument("--num-envs", type=positive_int, default=None, metavar="N",
                   help="envs side by side (--auto-reset; without it, the run's first N clips); default 1")
    p.add_argument("--no-camera", dest="camera", action="store_false", help="leave out the depth / segmentation images")
    p.add_argument("--no-ig", dest="ig", action="store_false", help="leave out the interaction-graph lines")
    p.add_argument("--no-reconstruction", dest="reconstruction", action="store_false",
                   help="student: leave out the world model's image reconstructions")
    p.add_argument("--data", default=None, help="clips (default: the run's data)")
    p.add_argument("--assets", default=None, help="object assets folder (default: the run's, or one next to the data)")
    p.add_argument("--object", dest="object_name", default=None, help="object (default: the run's)")
    p.add_argument("--device", default="cpu", type=device)
    p.add_argument("--solver", type=solver_name, default=None, metavar="NAME",
                   help="roll out under this Newton solver (default: the run's; mujoco_cpu simulates one env)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands._checkpoints import read_run_config, run_kind
    from dreamwarp.viz.rollout_view import (
        RolloutViewConfig,
        log_rollout,
        rollout_blueprint,
    )
    from dreamwarp.viz.student_rollout import view_student
    from dreamwarp.viz.teacher_rollout import view_teacher

    out = output_file(args, DEFAULT_OUT)
    ckpt = resolve_policy_checkpoint(args.checkpoint, kinds=("policy", "student"))
    student = run_kind(read_run_config(ckpt.parent / "config.json")) == "student"
    if student and not args.camera:
        raise UserError("dreamwarp view: --no-camera with a student checkpoint (the student acts on the camera's images)")
    if args.data is not None:
        check_in_path(args.data, "--data")
    view_cfg = RolloutViewConfig(ig=args.ig)
    with rerun_output(args, out, "dreamwarp_view") as rec:  # viewers checked first: a missing display costs no simulation
        t0 = time.perf_counter()
        common = {"clip_names": args.clip, "steps": args.steps, "auto_reset": args.auto_reset, "num_envs": args.num_envs,
                  "device": args.device, "data": absolute(args.data), "assets": assets_near(args.assets, args.data),
                  "object_name": args.object_name, "solver": args.solver}
        if student:
            view = view_student(ckpt, reconstruction=args.reconstruction, **common)
            extras = view.extras
        else:
            view, extras = view_teacher(ckpt, camera=args.camera, **common), None
        t1 = time.perf_counter()
        rec.send_blueprint(rollout_blueprint(view.record.num_envs, camera=args.camera, extras=extras, fps=view.record.fps,
                                             cfg=view_cfg))
        summary = log_rollout(rec, view.record, object_mesh=view.env.asset.mesh, extras=extras, cfg=view_cfg)
        rec.flush()
        t2 = time.perf_counter()
    r = view.record
    msg = (f"{ckpt} ({'student' if student else 'teacher'}, solver {r.simulation.get('solver')}): {r.num_envs} env(s), "
           f"{r.frames - 1} steps ({'auto-reset' if args.auto_reset else 'from each clip start'}), "
           f"{summary.episode_ends} episode end(s); rollout {t1 - t0:.2f} s, logging {t2 - t1:.2f} s")
    if out is not None:
        msg += f"; wrote {Path(out)} ({os.path.getsize(out) / 1e6:.2f} MB)"
    emit(msg)
    return 0
