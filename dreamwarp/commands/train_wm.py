# SPDX-License-Identifier: MIT
"""``dreamwarp train-wm``: train the world model offline from recorded rollouts (e.g. a teacher's).

    dreamwarp train-wm --rollouts DIR --preset default --out RUN --device cpu --steps 20000 [--resume]

The run directory gets ``config.json`` (the resolved config: the preset with the rollouts' dims), an atomically
written ``checkpoint.pt`` (every --save-every steps and at the end), ``metrics.jsonl``, TensorBoard events and,
with --holdout-envs K, ``eval.json`` (object-position error of the last K envs, never trained on). --resume
continues a run exactly (same batches, same result as an uninterrupted run) up to --steps; --overwrite moves an
old run aside. SIGINT / SIGTERM (Ctrl-C) stop it after the current step with checkpoint.pt saved (exit status
128 + the signal number; --resume continues it). The loop is :func:`dreamwarp.learn.world_model.run.train_world_model`.
"""

from __future__ import annotations

import argparse
import signal
import sys

from dreamwarp.commands._args import positive_int
from dreamwarp.commands._config_flags import add_overwrite_flag, defer_flags
from dreamwarp.models.wm_config import PRESETS


def _add_flags(p: argparse.ArgumentParser) -> None:
    from dreamwarp.commands._args import device, nonneg_int, positive_float
    from dreamwarp.commands._config_flags import Flag, add_config_flags
    from dreamwarp.learn.world_model.run import WorldModelRunConfig

    add_config_flags(p, WorldModelRunConfig, [
        Flag("rollouts", required=True),
        Flag("preset", choices=sorted(PRESETS)),
        Flag("device", type=device),
        Flag("steps", type=positive_int),
        Flag("seed"),
        Flag("holdout_envs", type=nonneg_int),
        Flag("save_every", type=positive_int),
        Flag("log_every", type=positive_int),
        Flag("lr", type=positive_float),
        Flag("compile"),
    ], field_defaults=True)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-wm", help="train the world model offline from recorded rollouts",
                       description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="run directory (config.json, checkpoint.pt, metrics.jsonl)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    add_overwrite_flag(p)
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's choice)")
    defer_flags(p, _add_flags)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from dreamwarp.commands._args import check_in_path, check_out_dir
    from dreamwarp.commands._config_flags import overrides_from_args
    from dreamwarp.learn.world_model.run import WorldModelRunConfig, train_world_model

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    check_out_dir(args.out)
    check_in_path(args.rollouts, "--rollouts", kind="dir")
    cfg = WorldModelRunConfig(**overrides_from_args(args, WorldModelRunConfig))
    result = train_world_model(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    if result.interrupted is not None:
        print(f"{result.interrupted}: stopped after step {result.step}; saved {result.checkpoint}; continue with --resume",
              file=sys.stderr)
        return 128 + int(signal.Signals[result.interrupted])
    return 0
