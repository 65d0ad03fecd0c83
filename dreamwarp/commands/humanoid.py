# SPDX-License-Identifier: MIT
"""``dreamwarp humanoid fk-error [PATH] [--json]``: how well each joint representation reproduces a clip."""

from __future__ import annotations

import argparse
import json

from dreamwarp.assets.fitting import FK_VARIANTS, SubjectSkeletons, fk_errors
from dreamwarp.commands._args import emit
from dreamwarp.data.dataset import load_clips


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("humanoid", help="the SMPL-X humanoid: forward-kinematics checks")
    hs = p.add_subparsers(dest="humanoid_cmd", required=True, metavar="<cmd>")
    fk = hs.add_parser(
        "fk-error",
        help="mean key-body FK error (cm) per clip: generic skeleton + rotation vectors, fitted + rotation vectors, fitted + converted joint coordinates",
    )
    fk.add_argument("path", nargs="?", default=None, help="clip file or folder (default: the embedded clips)")
    fk.add_argument("--json", action="store_true", help="print JSON instead of a table")
    fk.set_defaults(func=run_fk_error)


def run_fk_error(args: argparse.Namespace) -> int:
    clips = load_clips(args.path).clips  # a bad path or clip: one error line (the CLI)
    skeletons = SubjectSkeletons.fit(clips)
    rows = [{"clip": c.name, **fk_errors(c, skeletons.for_subject(c.subject))} for c in clips]
    mean = {v: sum(r[v] for r in rows) / len(rows) for v in FK_VARIANTS}
    if args.json:
        emit(json.dumps({"clips": rows, "mean": mean, "unit": "cm"}, indent=2))
        return 0
    width = max(len(r["clip"]) for r in rows + [{"clip": "mean"}])
    emit(f"{'clip':<{width}}  " + "  ".join(f"{v:>20}" for v in FK_VARIANTS) + "   (mean key-body error, cm)")
    for r in rows + [{"clip": "mean", **mean}]:
        emit(f"{r['clip']:<{width}}  " + "  ".join(f"{r[v]:>20.3f}" for v in FK_VARIANTS))
    return 0
