# SPDX-License-Identifier: MIT
"""``dreamwarp export``: a teacher checkpoint's policy alone, as one small file other commands take as a teacher; or
any teacher or student policy as an ONNX model of one control step with its deployment contract.

    dreamwarp export RUN/model_X.pt --out teacher.pt [--dtype auto|float32|float16] [--json]
    dreamwarp export RUN/model_X.pt --format onnx --out policy.onnx [--posterior auto|mode|sample] [--json]
    dreamwarp export --describe policy.onnx [--json]

ONNX (:mod:`dreamwarp.deploy.onnx_export`, docs/deployment.md; needs the ``deploy`` extra): a teacher's MLP with its
observation normaliser, a world-model student's filter step + heads + policy (the recurrent state in and out), a
direct-encoder student's encoder + policy; the metadata holds the robot, control rate, action mapping, PD gains, camera
and every input's layout, which ``--describe`` prints.

The file (:mod:`dreamwarp.learn.runners.teacher_export`) holds the actor, its log-std, its observation normaliser and
the run's config (network and env settings), at most 16 MiB; ``eval``, ``record-rollouts``, ``retarget``, ``view``
and ``train-student --teacher`` accept it in place of the checkpoint. ``--dtype auto`` keeps float32 when it fits,
else stores the MLP weights as float16 and prints the largest action difference that causes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dreamwarp.commands._args import check_out_file, emit
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
from dreamwarp.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    from dreamwarp.learn.runners.teacher_export import WEIGHT_DTYPES

    p = sub.add_parser("export", help="a teacher checkpoint's policy and normaliser only (<= 16 MiB), usable as a teacher; "
                                      "or a teacher / student policy as ONNX with its deployment contract",
                       description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", nargs="?", help="model_<iteration>.pt of a train-teacher / train-generalist run "
                   "(config.json beside it), or the run folder (its newest); with --format onnx also a train-student run's")
    p.add_argument("--out", default=None, help="file to write (.pt; .onnx with --format onnx)")
    p.add_argument("--format", choices=("torch", "onnx"), default=None,
                   help="torch: the teacher file other commands take (default); onnx: one control step as an ONNX model "
                        "(default when --out ends in .onnx)")
    p.add_argument("--posterior", choices=("auto", "mode", "sample"), default="auto",
                   help="ONNX of a world-model student: the filter's posterior draw (auto: the run's, as eval; sample "
                        "adds a uniform-noise input)")
    p.add_argument("--describe", default=None, metavar="POLICY.onnx", help="print the contract of an exported ONNX policy")
    p.add_argument("--dtype", choices=WEIGHT_DTYPES, default="auto",
                   help="MLP weights' dtype in the file (auto: float32 when it fits 16 MiB, else float16)")
    p.add_argument("--with-critic", action="store_true",
                   help="a continuation export for `train-teacher --init-from`: also the critic, its normaliser and the "
                        "iteration (may pass 16 MiB)")
    p.add_argument("--with-optimizer", action="store_true", help="with --with-critic: also Adam's state (float32)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.learn.runners.checkpoint import CheckpointError
    from dreamwarp.learn.runners.teacher_export import export_teacher, is_exported_teacher

    if args.describe is not None:
        return _describe(args)
    if args.checkpoint is None or args.out is None:
        raise UserError("export needs a checkpoint and --out (or --describe POLICY.onnx)")
    fmt = args.format or ("onnx" if args.out.endswith(".onnx") else "torch")
    if fmt == "onnx":
        if args.with_critic or args.with_optimizer:
            raise UserError("--with-critic / --with-optimizer make a torch continuation export; an ONNX model holds the "
                            "policy alone")
        return _export_onnx(args)
    if is_exported_teacher(args.checkpoint):
        raise UserError(f"{args.checkpoint}: is already an exported teacher (export reads a training checkpoint)")
    ckpt = resolve_policy_checkpoint(args.checkpoint)
    out = check_out_file(args.out, (".pt",))
    if out.exists() and not args.overwrite:
        raise UserError(f"--out {out}: file exists (pass --overwrite to replace it)")
    if out.resolve() == ckpt.resolve():
        raise UserError(f"--out {out}: is the checkpoint being exported")
    try:
        info = export_teacher(ckpt, out, weights_dtype=args.dtype, with_critic=args.with_critic,
                              with_optimizer=args.with_optimizer)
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


def _export_onnx(args: argparse.Namespace) -> int:
    from dreamwarp.deploy.onnx_export import export_onnx
    from dreamwarp.learn.runners.teacher_export import is_exported_teacher

    ckpt = Path(args.checkpoint)
    if not (ckpt.is_file() and is_exported_teacher(ckpt)):
        ckpt = resolve_policy_checkpoint(args.checkpoint, kinds=("policy", "student"))
    out = check_out_file(args.out, (".onnx",))
    if out.exists() and not args.overwrite:
        raise UserError(f"--out {out}: file exists (pass --overwrite to replace it)")
    if args.dtype != "auto":
        raise UserError("--dtype is for the torch teacher file; an ONNX model keeps float32 weights")
    info = export_onnx(ckpt, out, posterior=args.posterior)
    doc = {"out": str(info.path), "bytes": info.bytes, "mib": round(info.bytes / 2**20, 3), "kind": info.kind,
           "inputs": list(info.inputs), "max_action_diff": info.max_action_diff, "max_state_diff": info.max_state_diff,
           "probe_rows": info.probe_rows, "checkpoint": str(ckpt)}
    if args.json:
        emit(json.dumps(doc, indent=2))
    else:
        state = f", next state {info.max_state_diff:.3g}" if info.kind == "student" else ""
        emit(f"{info.path}: {doc['mib']} MiB ONNX {info.kind} policy, inputs {', '.join(info.inputs)}; onnxruntime vs "
             f"torch on {info.probe_rows} random inputs: largest action difference {info.max_action_diff:.3g}{state}")
        emit(f"contract: dreamwarp export --describe {info.path} (docs/deployment.md)")
    return 0


def _describe(args: argparse.Namespace) -> int:
    from dreamwarp.deploy.metadata import describe
    from dreamwarp.deploy.onnx_export import read_metadata

    if args.checkpoint is not None or args.out is not None:
        raise UserError("--describe prints an ONNX policy's contract: give no checkpoint or --out with it")
    contract, _ = read_metadata(args.describe)
    emit(json.dumps(contract, indent=2) if args.json else describe(contract, producer=str(args.describe)))
    return 0
