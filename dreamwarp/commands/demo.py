# SPDX-License-Identifier: MIT
"""``dreamwarp demo``: the pipeline's tiny preset on the embedded box clips, then a student rollout in Rerun.

    dreamwarp demo [--device D] [--out DIR] [--budget-minutes M] [--resume | --overwrite]

Trains a privileged teacher, records its rollouts with the camera, trains the world model on them, distils the
vision student, evaluates the teacher, the student and an untrained student for contrast, prints the table and
writes DIR/demo.rrd (the student on the first box clip: what it sees, the world model's predicted object beside
the simulated one, rewards and errors; open it with ``rerun DIR/demo.rrd``). Sized for about 10 minutes on 2 idle
cores; the training stages stop at their share of an 11-minute budget (``--budget-minutes``) so that a slow machine
still finishes (recording and evaluation are not capped). DIR (default ``dreamwarp-demo``) is a pipeline run folder: ``--resume`` continues an interrupted demo.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from dreamwarp.commands._args import check_out_dir, emit
from dreamwarp.commands.pipeline import add_run_flags, run_and_report

DEFAULT_OUT = "dreamwarp-demo"
DEMO_OBJECT = "box"
RRD_NAME = "demo.rrd"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the whole recipe in minutes on a CPU (tiny pipeline, embedded clips), then demo.rrd",
                       description=__doc__.splitlines()[0])
    p.add_argument("--out", default=DEFAULT_OUT, help=f"run folder (default {DEFAULT_OUT})")
    add_run_flags(p)
    p.set_defaults(func=run)


def write_recording(checkpoint: str | Path, path: Path, device: str, steps: int | None) -> str:
    """A student rollout (the first clip, evaluation mode) with its world-model streams, written to ``path``."""
    from dreamwarp.commands._args import atomic_output
    from dreamwarp.viz.rerun_log import close_recording, open_recording
    from dreamwarp.viz.rollout_view import (
        RolloutViewConfig,
        log_rollout,
        rollout_blueprint,
    )
    from dreamwarp.viz.student_rollout import view_student

    view = view_student(checkpoint, device=device, steps=steps)
    cfg = RolloutViewConfig()
    with atomic_output(path) as tmp:
        rec = open_recording("dreamwarp_demo", out=str(tmp))
        rec.send_blueprint(rollout_blueprint(view.record.num_envs, extras=view.extras, fps=view.record.fps, cfg=cfg))
        summary = log_rollout(rec, view.record, object_mesh=view.env.asset.mesh, extras=view.extras, cfg=cfg)
        rec.flush()
        close_recording(rec)
    return f"{summary.rows[0] - 1} steps of {view.record.clip_names[0]}"


def run(args: argparse.Namespace) -> int:
    from dreamwarp.pipeline import PipelineConfig, PipelineState, get_preset

    check_out_dir(args.out)
    t0 = time.perf_counter()
    cfg = PipelineConfig(preset="tiny", object_name=DEMO_OBJECT, device=args.device, budget_minutes=args.budget_minutes,
                         stage_minutes=dict(args.stage_budget), baselines=("untrained",))
    status = run_and_report(cfg, args.out, args)
    if status != 0:
        return status
    student = PipelineState.load(Path(args.out)).stages["student"].checkpoint
    rrd = Path(args.out) / RRD_NAME
    what = write_recording(student, rrd, args.device, get_preset("tiny").view_steps)
    print(f"wrote {rrd} ({what}, {os.path.getsize(rrd) / 1e6:.1f} MB): open it with `rerun {rrd}`; "
          f"demo took {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    emit(f"\nrecording: {rrd} (rerun {rrd})")
    return 0
