# SPDX-License-Identifier: MIT
"""``dreamwarp pipeline``: the whole DreamMimic recipe in one resumable run folder.

    dreamwarp pipeline --out RUN [--data D --assets A --object O] --preset tiny|gpu-1k --device D
                       [--budget-minutes M | --stage-budget STAGE=MIN ...] [--baselines untrained,zero] [--resume | --overwrite]

Stages (each the library function of its command, :mod:`dreamwarp.pipeline.stages`): train-teacher ->
record-rollouts (camera on) -> train-wm -> train-student (warm-started world model) -> eval of the teacher, the
student and the baselines -> the paper-layout table (printed, and RUN/table.md). RUN/pipeline.json records each
stage's status, wall time, env-steps, checkpoint and metrics. ``--budget-minutes`` is split over the training
stages by the preset (teacher 40 %, world model 10 %, student 35 %; the rest is left to recording and
evaluation); a stage at its budget saves and the pipeline goes on. ``--resume`` (a cluster job rerun with the
same command) skips finished stages and continues the one that stopped at its saved iteration. Exit status: 0
done, 2 bad input, 1 a stage failed (pipeline.json names the error), 128 + the signal number after SIGINT /
SIGTERM stopped a training stage (it saved).
"""

from __future__ import annotations

import argparse
import signal
import sys

from dreamwarp.commands._args import (
    absolute,
    assets_near,
    check_in_path,
    check_out_dir,
    device,
    emit,
    positive_float,
)


def _stage_budget(text: str) -> tuple[str, float]:
    from dreamwarp.pipeline.presets import BUDGETED

    name, sep, minutes = text.partition("=")
    if not sep or name not in BUDGETED:
        raise argparse.ArgumentTypeError(f"expected STAGE=MINUTES with STAGE one of {', '.join(BUDGETED)}, got {text!r}")
    return name, positive_float(minutes)


def _baselines(text: str) -> tuple[str, ...]:
    from dreamwarp.pipeline.presets import BASELINES

    names = tuple(n for n in text.split(",") if n) if text not in ("", "none") else ()
    bad = [n for n in names if n not in BASELINES]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown baseline(s) {', '.join(bad)}; choose from {', '.join(BASELINES)} (or none)")
    return names


def add_run_flags(p: argparse.ArgumentParser) -> None:
    """Flags shared with ``dreamwarp demo``: device, budgets, resume / overwrite."""
    p.add_argument("--device", type=device, default="cpu", help="cpu, cuda:0, ... (every stage)")
    p.add_argument("--budget-minutes", type=positive_float, default=None, metavar="M",
                   help="whole-run time budget, split over the training stages by the preset (tiny: 11 by default)")
    p.add_argument("--stage-budget", type=_stage_budget, action="append", default=[], metavar="STAGE=MIN",
                   help="time budget of one training stage (teacher, world_model, student), overriding the split")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue the run in --out where it stopped")
    g.add_argument("--overwrite", action="store_true", help="move an existing run in --out aside and start over")


def register(sub: argparse._SubParsersAction) -> None:
    from dreamwarp.pipeline.presets import PRESETS

    p = sub.add_parser("pipeline", help="teacher -> rollouts -> world model -> student -> eval -> table, resumable",
                       description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="run folder (pipeline.json and one folder per stage)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None, help="stage sizes (default tiny; --resume: the run's)")
    p.add_argument("--data", default=None, help="clips (default: the embedded clips)")
    p.add_argument("--assets", default=None, help="object assets folder (default: $DREAMWARP_ASSETS or one next to the data)")
    p.add_argument("--object", dest="object_name", default=None, help="the object to learn (required when the data holds several)")
    p.add_argument("--seed", type=int, default=None, help="(default 0; --resume: the run's)")
    p.add_argument("--baselines", type=_baselines, default=None, metavar="LIST",
                   help="extra policies to evaluate, comma-separated: untrained (the student's networks untrained), "
                        "zero (zero actions); 'none' for none (default untrained; --resume: the run's)")
    p.add_argument("--reference", choices=("mocap", "retarget"), default=None,
                   help="the clips the student tracks and is scored against: retarget (the teacher's corrected "
                        "rollouts, made into RUN/student/reference/; the gpu-1k default) or mocap (the tiny default: a "
                        "teacher of minutes completes no clip); docs/reference.md")
    p.add_argument("--reference-data", default=None, metavar="DIR",
                   help="retargeted clips to track instead of the teacher's own: a dreamwarp retarget folder or "
                        "InterMimic's OMOMO_retarget set (implies --reference retarget)")
    add_run_flags(p)
    p.set_defaults(func=run)


def run_and_report(cfg, out: str, args: argparse.Namespace, preset=None) -> int:
    """Run the pipeline; the stage summary to stderr, the table to stdout; returns the exit status."""
    from pathlib import Path

    from dreamwarp.errors import UserError
    from dreamwarp.pipeline import (
        STATE_NAME,
        PipelineInterrupted,
        PipelineState,
        run_pipeline,
        summary_lines,
    )

    try:
        state = run_pipeline(cfg, out, resume=args.resume, overwrite=args.overwrite, preset=preset)
    except PipelineInterrupted as e:
        print(str(e), file=sys.stderr)
        return 128 + int(signal.Signals[e.signal_name]) if e.signal_name in signal.Signals.__members__ else 1
    except UserError:
        raise
    except Exception:
        if not (Path(out) / STATE_NAME).is_file() or getattr(args, "verbose", False):
            raise
        failed = [(s, r) for s, r in PipelineState.load(Path(out)).stages.items() if r.status == "failed"]
        if not failed:
            raise
        stage, rec = failed[0]
        print(f"error: pipeline stage {stage} failed: {rec.error} ({Path(out) / STATE_NAME}; -v for the traceback; "
              "continue with --resume)", file=sys.stderr)
        return 1
    print("\n".join(summary_lines(state)), file=sys.stderr)
    emit((state.path.parent / "table.md").read_text().rstrip())
    return 0


def run(args: argparse.Namespace) -> int:
    from dreamwarp.errors import UserError
    from dreamwarp.pipeline import PipelineConfig

    check_out_dir(args.out)
    if args.data is not None:
        check_in_path(args.data, "--data")
    if args.reference_data is not None:
        check_in_path(args.reference_data, "--reference-data")
        if args.reference == "mocap":
            raise UserError("--reference-data names retargeted clips: it goes with --reference retarget, not mocap")
    if not args.resume:  # the object is checked before any stage runs (a resume checks the run's own settings)
        from dreamwarp.data.dataset import clips_of_object, load_clips

        clips_of_object(load_clips(args.data).clips, args.object_name, args.data or "the embedded clips")
    given = {"preset": args.preset, "data": absolute(args.data), "object_name": args.object_name, "seed": args.seed,
             "baselines": args.baselines, "reference": args.reference, "reference_data": absolute(args.reference_data),
             "device": args.device, "budget_minutes": args.budget_minutes, "stage_minutes": dict(args.stage_budget) or None}
    if args.resume:  # the options left out take the run's saved values (pipeline.json)
        from dreamwarp.pipeline.run import resumed_config

        given["assets"] = assets_near(args.assets, args.data) if args.assets or args.data else None
        return run_and_report(resumed_config(args.out, given), args.out, args)
    given["assets"] = assets_near(args.assets, args.data)
    cfg = PipelineConfig(**{"preset": "tiny", "seed": 0} | {k: v for k, v in given.items() if v is not None})
    return run_and_report(cfg, args.out, args)
