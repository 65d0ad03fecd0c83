# SPDX-License-Identifier: MIT
"""``dreamwarp bench onnx CKPT``: one control step of an exported ONNX policy in onnxruntime against the torch step it
was exported from, in the same run.

The checkpoint (teacher, world-model student or direct student) is exported to a temporary ONNX file
(:func:`~dreamwarp.deploy.onnx_export.export_onnx`); both then act on the same probe inputs of ``--rows`` envs:
onnxruntime's CPU session and the torch module under ``no_grad`` (CPU, ``--threads`` threads each). Time per step =
median of three timed batches of ``--steps`` calls after ``--warmup`` untimed ones, the two runtimes taking turns so
that a change of machine load hits both alike. Needs the ``deploy`` extra.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dreamwarp.commands._args import emit, positive_int


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("onnx", help="an exported ONNX policy's step in onnxruntime vs its torch step (same inputs)")
    p.add_argument("checkpoint", help="teacher or student checkpoint (or run folder, or a `dreamwarp export` teacher)")
    p.add_argument("--rows", type=positive_int, default=1, help="envs per step (1: a robot's controller)")
    p.add_argument("--steps", type=positive_int, default=200, help="steps per timed batch")
    p.add_argument("--warmup", type=int, default=20, help="untimed steps first")
    p.add_argument("--threads", type=positive_int, default=1, help="CPU threads for both runtimes")
    p.add_argument("--posterior", choices=("auto", "mode", "sample"), default="auto",
                   help="world-model students: the posterior draw of the exported graph (as `export --posterior`)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


def _per_step_ms(fns: dict[str, Callable[[], Any]], steps: int, warmup: int) -> dict[str, float]:
    """Median ms per call of each function, three timed batches each, the functions taking turns."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(3):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            times[k].append((time.perf_counter() - t0) * 1e3 / steps)
    return {k: statistics.median(v) for k, v in times.items()}


def run(args: argparse.Namespace) -> int:
    import torch

    from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
    from dreamwarp.deploy.onnx_export import (
        _random_inputs,
        export_onnx,
        load_step,
        require_onnx,
    )
    from dreamwarp.learn.runners.teacher_export import is_exported_teacher

    _, ort = require_onnx()
    ckpt = Path(args.checkpoint)
    if not (ckpt.is_file() and is_exported_teacher(ckpt)):
        ckpt = resolve_policy_checkpoint(args.checkpoint, kinds=("policy", "student"))
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "policy.onnx"
        info = export_onnx(ckpt, out, posterior=args.posterior)
        step = load_step(ckpt, posterior=args.posterior)
        module, names = step.module, tuple(step.module.input_names)
        shapes = {n: tuple(step.example[n].shape[1:]) for n in names}
        inputs = _random_inputs(names, shapes, args.rows, 2)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = args.threads
        sess = ort.InferenceSession(str(out), opts, providers=["CPUExecutionProvider"])
        feed = {n: inputs[n].numpy() for n in names}
        ordered = [inputs[n] for n in names]

        def torch_step() -> Any:
            with torch.no_grad():
                return module(*ordered)

        ms = _per_step_ms({"onnxruntime": lambda: sess.run(None, feed), "torch": torch_step}, args.steps, args.warmup)
    doc = {"bench": "onnx", "checkpoint": str(ckpt), "kind": info.kind, "rows": args.rows, "threads": args.threads,
           "steps": args.steps, "onnx_mib": round(info.bytes / 2**20, 3), "onnxruntime_ms": round(ms["onnxruntime"], 4),
           "torch_ms": round(ms["torch"], 4), "torch_over_onnxruntime": round(ms["torch"] / ms["onnxruntime"], 2),
           "max_action_diff": info.max_action_diff, "onnxruntime": ort.__version__, "torch": torch.__version__}
    if args.json:
        emit(json.dumps(doc, indent=2))
    else:
        emit(f"{info.kind} {doc['onnx_mib']} MiB, {args.rows} env(s), {args.threads} thread(s): onnxruntime "
             f"{doc['onnxruntime_ms']:.3f} ms/step, torch {doc['torch_ms']:.3f} ms/step "
             f"({doc['torch_over_onnxruntime']}x); largest action difference {info.max_action_diff:.2g}")
    return 0
