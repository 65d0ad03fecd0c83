# SPDX-License-Identifier: MIT
"""``dreamwarp retarget CHECKPOINT --out DIR``: the teacher-corrected reference (docs/student.md#reference).

    dreamwarp retarget TEACHER_CKPT --out DIR [--data D] [--assets A] [--object O] [--device D] [--min-fraction F] [--json]

Rolls the teacher out on every clip as ``dreamwarp eval`` does (frame 0, deterministic mean actions, no
reset) and writes the simulated states of the clips it completes as ``<clip name>.pt`` files in the clip
format, with ``retarget.json`` (checkpoint, data, per clip: frames kept, success, failure, tracking errors).
DIR then works as ``--data`` for every command (real objects still need ``--assets``). The folder is written
under a temporary name and renamed at the end; an existing DIR must be empty.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dreamwarp.commands._args import (
    absolute,
    assets_near,
    atomic_output,
    check_in_path,
    check_out_dir,
    device,
    emit,
)
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
from dreamwarp.errors import UserError


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from e
    if not 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a fraction in (0, 1]")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("retarget", help="teacher-corrected reference: the teacher's simulated states as a new clip set",
                       description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="model_<iteration>.pt of a teacher run (config.json beside it), or the run folder (its newest)")
    p.add_argument("--out", required=True, help="folder to write the retargeted clips and retarget.json into (new or empty)")
    p.add_argument("--data", default=None, help="clip file or folder (default: the teacher's data)")
    p.add_argument("--assets", default=None, help="object assets folder (default: the teacher's, or one next to the data)")
    p.add_argument("--object", dest="object_name", default=None, help="object (default: the teacher's / the data's only one)")
    p.add_argument("--device", default="cpu", type=device)
    p.add_argument("--min-fraction", type=_fraction, default=1.0,
                   help="also keep a failed clip, truncated before the failure, when it keeps at least this fraction "
                        "of its frames (default 1: completed clips only)")
    p.add_argument("--compare", default=None, metavar="DIR",
                   help="also compare the written clips with another reference of the same clips (e.g. InterMimic's "
                        "OMOMO_retarget set): per clip key-body and object distances, printed and written to "
                        "DIR_OUT/compare.json (docs/reference.md)")
    p.add_argument("--json", action="store_true", help="print retarget.json instead of the summary line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.learn.runners.retarget import REPORT_NAME, retarget_checkpoint, write_retarget

    ckpt = resolve_policy_checkpoint(args.checkpoint)
    out = check_out_dir(args.out)
    if out.is_dir() and any(out.iterdir()):
        raise UserError(f"--out {out}: folder is not empty (retarget writes a new clip set; choose a new or empty folder)")
    if args.data is not None:
        check_in_path(args.data, "--data")
    if args.compare is not None:
        check_in_path(args.compare, "--compare")
    result = retarget_checkpoint(str(ckpt), data=absolute(args.data), assets=assets_near(args.assets, args.data),
                                 object_name=args.object_name, device=args.device, min_fraction=args.min_fraction)
    comparison = compare_with(result, args.compare) if args.compare is not None else None
    with atomic_output(out) as tmp:
        write_retarget(result, tmp)
        if comparison is not None:
            (Path(tmp) / COMPARE_NAME).write_text(json.dumps({"other": str(Path(args.compare).absolute()),
                                                             **comparison.to_json()}, indent=2) + "\n")
    if args.json:
        emit(json.dumps(result.to_json(), indent=2))
    else:
        s = result.summary()
        emit(f"{s['kept']} of {s['clips']} clips kept ({s['succeeded']} completed), {s['frames_kept']} of {s['frames_source']} "
             f"frames: {Path(out)} ({REPORT_NAME})")
    if comparison is None:
        return 0
    if not comparison.rows:  # the retarget is written; the comparison had nothing to compare
        print(f"error: --compare {args.compare}: no clip of it has a kept clip's name and frames "
              f"({len(result.clips)} kept)", file=sys.stderr)
        return 1
    if not args.json:
        from dreamwarp.data.reference_compare import format_comparison

        emit(format_comparison(comparison, "ours", Path(args.compare).name).rstrip("\n"))
    return 0


COMPARE_NAME = "compare.json"


def compare_with(result, other: str):  # -> dreamwarp.data.reference_compare.Comparison
    """The kept clips of a retarget against the clips of the same names in ``other`` (and the MoCap clips it was made
    from)."""
    from dreamwarp.assets.robots import get_robot
    from dreamwarp.data.dataset import load_clips
    from dreamwarp.data.reference_compare import compare_clips

    theirs = load_clips(other).clips
    mocap = load_clips(result.meta.get("data")).clips
    # the clips are in the SMPL-X clip format whatever robot tracked them: its key bodies are the compared ones
    return compare_clips(result.clips, theirs, mocap, key_body_ids=get_robot("smplx").key_body_ids)
