# SPDX-License-Identifier: MIT
"""``dreamwarp record-rollouts``: record a teacher's rollouts (camera on) for offline world-model training.

    dreamwarp record-rollouts [CHECKPOINT] --out DIR --steps K --num-envs N --device D [--data PATH] [--object NAME]
                              [--noise S] [--seed S] [--rollout-length L]

Without CHECKPOINT the actions are zeros plus the noise (smoke runs, tests). The directory is then read by
``dreamwarp train-wm --rollouts DIR`` and ``dreamwarp eval-wm --rollouts DIR``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from dreamwarp.commands._args import (
    absolute,
    assets_near,
    check_in_path,
    check_out_dir,
    device,
    emit,
    nonneg_float,
    positive_int,
)
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record-rollouts", help="record a teacher's rollouts (images, proprio, privileged targets) for train-wm",
                       description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", nargs="?", default=None,
                   help="model_<it>.pt of a train-teacher run (config.json beside it); omitted: zero actions + noise")
    p.add_argument("--out", required=True, help="rollout directory to write (dreamwarp.learn.rollouts.file format)")
    p.add_argument("--steps", type=positive_int, required=True, help="rows per env: the reset plus K - 1 control steps")
    p.add_argument("--num-envs", type=positive_int, default=8)
    p.add_argument("--device", default="cpu", type=device, help="cpu, cuda, cuda:1, ...")
    p.add_argument("--data", default=None, help="clip file or folder (default: the teacher's data / the embedded clips)")
    p.add_argument("--assets", default=None, help="object assets folder (default: the teacher's)")
    p.add_argument("--object", dest="object_name", default=None, help="object (default: the teacher's / the data's only one)")
    p.add_argument("--noise", type=nonneg_float, default=None, help="std of Gaussian action noise (default: the teacher's sigma 0.055)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rollout-length", type=int, default=None,
                   help="episode cap in control steps (default: InterMimic's 300; shorter gives more episode starts)")
    p.add_argument("--chunk-steps", type=positive_int, default=64, help="steps per chunk file")
    p.add_argument("--overwrite", action="store_true", help="replace a rollout already in --out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.data.clip import ClipError
    from dreamwarp.learn.rollouts.file import RolloutFormatError
    from dreamwarp.learn.rollouts.record import record_teacher_rollouts
    from dreamwarp.tasks.terminations import TerminationConfig

    ckpt = None if args.checkpoint is None else str(resolve_policy_checkpoint(args.checkpoint))
    check_out_dir(args.out)
    if args.data is not None:
        check_in_path(args.data, "--data")
    terms = None
    if args.rollout_length is not None:
        if args.rollout_length < 2:
            print(f"error: --rollout-length must be >= 2, got {args.rollout_length}", file=sys.stderr)
            return 2
        terms = dataclasses.replace(TerminationConfig(), rollout_length=args.rollout_length)
    try:
        summary = record_teacher_rollouts(ckpt, args.out, steps=args.steps, num_envs=args.num_envs,
                                          device=args.device, data=absolute(args.data), object_name=args.object_name, seed=args.seed,
                                          action_noise=args.noise, assets=assets_near(args.assets, args.data), terminations=terms,
                                          chunk_steps=args.chunk_steps, overwrite=args.overwrite)
    except (ClipError, FileNotFoundError, RolloutFormatError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    emit(json.dumps(summary))
    return 0
