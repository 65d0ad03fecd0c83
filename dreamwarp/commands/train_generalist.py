# SPDX-License-Identifier: MIT
"""``dreamwarp train-generalist``: distil specialist teachers (one per object) into one (docs/training.md#generalist-distillation)."""

from __future__ import annotations

import argparse

from dreamwarp.commands._config_flags import defer_flags


def _add_flags(p: argparse.ArgumentParser) -> None:
    from dreamwarp.commands._args import (
        device,
        nonneg_int,
        positive_float,
        positive_int,
    )
    from dreamwarp.commands._config_flags import Flag, add_config_flags, add_overwrite_flag
    from dreamwarp.learn.algorithms.distillation import DistillationConfig
    from dreamwarp.learn.runners.teacher import FLAGS, TeacherRunConfig

    add_config_flags(p, TeacherRunConfig, [
        Flag("iterations", type=positive_int, required=True, help="total distillation iterations"),
        Flag("device", type=device, default="cpu"),
        Flag("num_envs", type=positive_int, help="envs per object (default: each specialist's)"),
    ], names=FLAGS)
    add_config_flags(p, DistillationConfig, [
        Flag("schedule", choices=("dagger", "intermimic"),
             help="dagger: pure imitation; intermimic: E.1 phases with PPO after imitation"),
        Flag("beta_start", type=nonneg_int, help="iteration from which teacher-driven rollouts decay (E.1: 500)"),
        Flag("beta_decay", type=positive_int, help="iterations over which they decay to 0 (E.1: 5000)"),
    ], field_defaults=True)
    add_config_flags(p, TeacherRunConfig, [
        Flag("save_interval", type=positive_int, default=500),
        Flag("ppo.learning_rate", type=positive_float, help="learning rate (default: the specialists' preset)"),
    ], names=FLAGS)
    add_overwrite_flag(p)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-generalist", help="distil specialist teachers (one per object) into one generalist teacher")
    p.add_argument("--teacher", dest="teachers", action="append", required=True, metavar="CKPT",
                   help="a specialist's model_XXXXXX.pt (repeat, one per object)")
    p.add_argument("--out", required=True, help="run folder of the generalist")
    defer_flags(p, _add_flags)  # TeacherRunConfig's module imports the simulator: only when train-generalist runs
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands._config_flags import overrides_from_args
    from dreamwarp.commands.train_teacher import exit_status
    from dreamwarp.learn.algorithms.distillation import DistillationConfig
    from dreamwarp.learn.runners.generalist import train_generalist
    from dreamwarp.learn.runners.teacher import TeacherRunConfig

    from dreamwarp.commands._checkpoints import resolve_policy_checkpoint

    teachers = [str(resolve_policy_checkpoint(t, "--teacher")) for t in args.teachers]  # a world-model run: named as one
    given = overrides_from_args(args, TeacherRunConfig)
    dist = overrides_from_args(args, DistillationConfig)  # schedule, beta_start, beta_decay (their defaults: E.1's)
    return exit_status(lambda: train_generalist(teachers, args.out, iterations=given["iterations"],
                                                device=given["device"], num_envs=given.get("num_envs"),
                                                save_interval=given["save_interval"],
                                                learning_rate=given.get("ppo.learning_rate"), overwrite=args.overwrite,
                                                **dist), _finished)


def _finished(runner) -> int:
    """0 and the expert loss of the last iteration, or 128 + the signal number when SIGINT / SIGTERM stopped it."""
    from dreamwarp.commands._args import emit
    from dreamwarp.commands.train_teacher import stopped

    code = stopped(runner)
    if code is not None:
        return code
    last = runner.history[-1] if runner.history else {}
    emit(f"generalist trained to iteration {runner.iteration}; expert loss {last.get('loss/expert_loss', float('nan')):.4g}")
    return 0
