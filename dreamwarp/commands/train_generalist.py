# SPDX-License-Identifier: MIT
"""``dreamwarp train-generalist``: distil specialist teachers (one per object) into one (docs/training.md#generalist-distillation)."""

from __future__ import annotations

import argparse
import signal
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-generalist", help="distil specialist teachers (one per object) into one generalist teacher")
    p.add_argument("--teacher", dest="teachers", action="append", required=True, metavar="CKPT",
                   help="a specialist's model_XXXXXX.pt (repeat, one per object)")
    p.add_argument("--out", required=True, help="run folder of the generalist")
    p.add_argument("--iterations", type=int, required=True)
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-envs", type=int, default=None, help="envs per object (default: each specialist's)")
    p.add_argument("--schedule", choices=("dagger", "intermimic"), default="dagger",
                   help="dagger: pure imitation; intermimic: E.1 phases with PPO after imitation")
    p.add_argument("--beta-start", type=int, default=500, help="iteration from which teacher-driven rollouts decay (E.1: 500)")
    p.add_argument("--beta-decay", type=int, default=5000, help="iterations over which they decay to 0 (E.1: 5000)")
    p.add_argument("--save-interval", type=int, default=500)
    p.add_argument("--lr", type=float, default=None, help="learning rate (default: the specialists' preset)")
    p.add_argument("--overwrite", action="store_true", help="--out already holds a run: move it aside to OUT.old-<UTC time>")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands._args import emit
    from dreamwarp.data.clip import ClipError
    from dreamwarp.learn.generalist import train_generalist
    from dreamwarp.learn.runner import NonFiniteError

    try:
        runner = train_generalist(args.teachers, args.out, iterations=args.iterations, device=args.device, num_envs=args.num_envs,
                                  schedule=args.schedule, beta_start=args.beta_start, beta_decay=args.beta_decay,
                                  save_interval=args.save_interval, learning_rate=args.lr, overwrite=args.overwrite)
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except (ClipError, FileNotFoundError, FileExistsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if runner.interrupted is not None:
        print(f"{runner.interrupted}: stopped after iteration {runner.iteration}"
              f"{f'; saved {runner.last_saved}' if runner.last_saved is not None else ''}", file=sys.stderr)
        return 128 + int(signal.Signals[runner.interrupted]) if runner.interrupted in signal.Signals.__members__ else 1
    last = runner.history[-1] if runner.history else {}
    emit(f"generalist trained to iteration {runner.iteration}; expert loss {last.get('loss/expert_loss', float('nan')):.4g}")
    return 0
