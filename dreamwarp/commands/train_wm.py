# SPDX-License-Identifier: MIT
"""``dreamwarp train-wm``: train the world model offline from recorded rollouts (e.g. a teacher's).

    dreamwarp train-wm --rollouts DIR --preset default --out RUN --device cpu --steps 20000 [--resume]

The run directory gets ``config.json`` (the resolved config: the preset with the rollouts' dims), an atomically
written ``checkpoint.pt`` (every --save-every steps and at the end), ``metrics.jsonl``, TensorBoard events and,
with --holdout-envs K, ``eval.json`` (object-position error of the last K envs, never trained on). --resume
continues a run exactly (same batches, same result as an uninterrupted run) up to --steps; --overwrite moves an
old run aside. The loop is :func:`dreamwarp.learn.wm_run.train_world_model`.
"""

from __future__ import annotations

import argparse

import torch

from dreamwarp.commands._args import (
    check_in_path,
    check_out_dir,
    device,
    nonneg_int,
    positive_float,
    positive_int,
)
from dreamwarp.models.wm_config import PRESETS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-wm", help="train the world model offline from recorded rollouts",
                       description=__doc__.splitlines()[0])
    p.add_argument("--rollouts", required=True, help="rollout directory (dreamwarp.learn.rollout_file format)")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="world-model preset (default: default)")
    p.add_argument("--out", required=True, help="run directory (config.json, checkpoint.pt, metrics.jsonl)")
    p.add_argument("--device", default="cpu", type=device, help="cpu, cuda, cuda:1, ...")
    p.add_argument("--steps", type=positive_int, default=10000, help="total gradient steps of the run")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--overwrite", action="store_true", help="--out already holds a run: move it aside to OUT.old-<UTC time>")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--holdout-envs", type=nonneg_int, default=0, help="leave the last K envs out of training; evaluate on them")
    p.add_argument("--save-every", type=positive_int, default=1000)
    p.add_argument("--log-every", type=positive_int, default=100)
    p.add_argument("--lr", type=positive_float, default=None, help="override optim.lr")
    p.add_argument("--compile", action="store_true", help="torch.compile the loss")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's choice)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.learn.wm_run import WorldModelRunConfig, train_world_model

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    check_out_dir(args.out)
    check_in_path(args.rollouts, "--rollouts", kind="dir")
    cfg = WorldModelRunConfig(rollouts=args.rollouts, preset=args.preset, device=args.device, steps=args.steps, seed=args.seed,
                              holdout_envs=args.holdout_envs, save_every=args.save_every, log_every=args.log_every, lr=args.lr,
                              compile=args.compile)
    train_world_model(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    return 0
