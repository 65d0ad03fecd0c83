# SPDX-License-Identifier: MIT
"""``dreamwarp export``: a teacher checkpoint's policy alone, as one small file other commands take as a teacher.

    dreamwarp export RUN/model_X.pt --out teacher.pt [--dtype auto|float32|float16] [--json]

The file (:mod:`dreamwarp.learn.runners.teacher_export`) holds the actor, its log-std, its observation normaliser and
the run's config (network and env settings), at most 16 MiB; ``eval``, ``record-rollouts``, ``retarget``, ``view``
and ``train-student --teacher`` accept it in place of the checkpoint. ``--dtype auto`` keeps float32 when it fits,
else stores the MLP weights as float16 and prints the largest action difference that causes.
"""

from __future__ import annotations

import argparse
import json

from dreamwarp.commands._args import check_out_file, emit
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
from dreamwarp.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    from dreamwarp.learn.runners.teacher_export import WEIGHT_DTYPES

    p = sub.add_parser("export", help="a teacher checkpoint's policy and normaliser only (<= 16 MiB), usable as a teacher",
                       description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="model_<iteration>.pt of a train-teacher / train-generalist run (config.json beside it), "
                                      "or the run folder (its newest)")
    p.add_argument("--out", required=True, help="file to write (.pt)")
    p.add_argument("--dtype", choices=WEIGHT_DTYPES, default="auto",
                   help="MLP weights' dtype in the file (auto: float32 when it fits 16 MiB, else float16)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.learn.runners.checkpoint import CheckpointError
    from dreamwarp.learn.runners.teacher_export import export_teacher, is_exported_teacher

    if is_exported_teacher(args.checkpoint):
        raise UserError(f"{args.checkpoint}: is already an exported teacher (export reads a training checkpoint)")
    ckpt = resolve_policy_checkpoint(args.checkpoint)
    out = check_out_file(args.out, (".pt",))
    if out.exists() and not args.overwrite:
        raise UserError(f"--out {out}: file exists (pass --overwrite to replace it)")
    if out.resolve() == ckpt.resolve():
        raise UserError(f"--out {out}: is the checkpoint being exported")
    try:
        info = export_teacher(ckpt, out, weights_dtype=args.dtype)
    except CheckpointError as e:
        raise UserError(str(e)) from e
    doc = {"out": str(info.path), "bytes": info.bytes, "mib": round(info.bytes / 2**20, 3), "weights_dtype": info.weights_dtype,
           "actor_parameters": info.parameters, "max_action_diff": info.max_action_diff, "probe_rows": info.probe_rows,
           "checkpoint": str(ckpt)}
    if args.json:
        emit(json.dumps(doc, indent=2))
    else:
        emit(f"{info.path}: {doc['mib']} MiB, {info.parameters} actor parameters in {info.weights_dtype}; largest action "
             f"difference to {ckpt.name} on {info.probe_rows} observations: {info.max_action_diff:.3g}")
    return 0
