# SPDX-License-Identifier: MIT
"""``dreamwarp train-teacher``: PPO teacher on HoiEnv (docs/training.md), resumable.

Exit status: 0 trained to the target (or the time limit), 2 bad input (one ``error:`` line: a run
folder that already holds a run, ``--resume`` of a folder without a checkpoint or with flags the saved
run cannot take, unreadable clips), 1 a training failure (a NaN reward term), 128 + the signal number
after SIGINT / SIGTERM stopped it (a checkpoint of the last finished iteration is saved).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable
from typing import Any

from dreamwarp.commands._config_flags import defer_flags
from dreamwarp.learn.runners.teacher_presets import PRESETS

DEFAULT_PRESET = "tiny"


def _flags() -> list:
    """train-teacher's config flags (TeacherRunConfig fields; names from teacher.FLAGS, help from the fields'
    comments unless given here)."""
    from dreamwarp.assets.robots import ROBOT_NAMES
    from dreamwarp.commands._args import nonneg_float, positive_float
    from dreamwarp.commands._config_flags import Flag, run_flags, size_flags, task_flags

    return [
        *task_flags(), Flag("robot", choices=ROBOT_NAMES),
        Flag("preset", choices=sorted(PRESETS), help=f"size and recipe (default: {DEFAULT_PRESET})"),
        *size_flags(), Flag("solver"),
        Flag("object_mass_scale", type=positive_float),
        Flag("compile", help="torch.compile the env's task terms (default: on for the gpu presets, off for tiny)"),
        Flag("ppo.learning_rate", type=positive_float, help="override the preset's PPO learning rate"),
        Flag("network.actor_output_gain", type=nonneg_float,
             help="override the scale of the actor's last layer at initialisation (0.01: start at actions ~ 0)"),
        Flag("action_mode", choices=("absolute", "residual"),
             help="absolute: B.5 joint-angle targets (default, as InterMimic); residual: targets around the clip's pose"),
        Flag("residual_scale", type=positive_float, help="residual mode: action scale as a fraction of B.5's"),
        *run_flags(segments="whole clips (default) or only their still phases (root slower than 0.15 m/s for 20+ "
                            "frames)", save_every="600 for the gpu presets"),
    ]


def _add_flags(p: argparse.ArgumentParser) -> None:
    from dreamwarp.commands._config_flags import add_run_flags
    from dreamwarp.learn.runners.teacher import FLAGS, RESUMABLE, TeacherRunConfig

    add_run_flags(p, TeacherRunConfig, _flags(), names=FLAGS, resumable=RESUMABLE)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-teacher", help="train a privileged PPO teacher on HOI clips")
    p.add_argument("--out", required=True, help="run folder: checkpoints, config.json, metrics.jsonl, TensorBoard events")
    p.add_argument("--init-from", default=None, metavar="FILE",
                   help="start a new run in --out from a continuation export (`dreamwarp export CKPT --with-critic`): its "
                        "weights, normalisers, config and iteration; only the flags --resume may change, --data and "
                        "--assets may be given")
    p.add_argument("--graph-step", action="store_true",
                   help="CUDA: capture the env's whole control step (physics, task terms, resets) in one CUDA graph; the "
                        "same numbers as without, not saved with the run (docs/simulator.md#cuda-graph)")
    defer_flags(p, _add_flags)  # TeacherRunConfig's module imports the simulator: only when train-teacher runs
    p.set_defaults(func=run)


def run_config(args: argparse.Namespace):  # -> TeacherRunConfig
    """The run's config from the parsed flags: the preset with the given settings, or with ``--resume`` the saved
    run's (:func:`~dreamwarp.learn.runners.teacher.resume_config` refuses flags it cannot honour)."""
    from dreamwarp.commands._config_flags import overrides_from_args, run_config_from_args
    from dreamwarp.learn.runners.teacher import FLAGS, PATH_FIELDS, RESUMABLE, TeacherRunConfig

    if getattr(args, "init_from", None) is not None:
        from dreamwarp.errors import UserError
        from dreamwarp.learn.runners.teacher_init import init_config

        if args.resume:
            raise UserError("--init-from starts a new run from an export; --resume continues the run in --out: give one")
        return init_config(args.init_from, overrides_from_args(args, TeacherRunConfig), flags=FLAGS)
    return run_config_from_args(args, TeacherRunConfig, DEFAULT_PRESET, names=FLAGS, path_fields=PATH_FIELDS,
                                resumable=RESUMABLE)


def run(args: argparse.Namespace) -> int:
    from functools import partial

    from dreamwarp.learn.runners.teacher import train_teacher

    return train_and_report(args, run_config, partial(train_teacher, init_from=getattr(args, "init_from", None),
                                                      graph_step=getattr(args, "graph_step", False)))


def train_and_report(args: argparse.Namespace, config: Callable[[argparse.Namespace], Any], train: Callable[..., Any]) -> int:
    """A resumable training verb's run (train-teacher, train-student, train-dreamer): ``train(config(args), args.out,
    resume=, overwrite=)`` with the exit status of :func:`exit_status` and :func:`finished`. A run that fails before
    it wrote anything (an unknown --object, clips that do not load) leaves no empty --out folder behind."""
    from pathlib import Path

    out = Path(args.out)
    existed = out.exists()
    code = exit_status(lambda: train(config(args), args.out, resume=args.resume, overwrite=args.overwrite), finished)
    if code != 0 and not existed and out.is_dir() and not any(out.iterdir()):
        out.rmdir()
    return code


def exit_status(start: Callable[[], Any], report: Callable[[Any], int]) -> int:
    """``report(start())`` for a training verb (every train-*): exit status 1 when training failed (a non-finite
    reward term or loss), 2 for bad input (clips, folders, settings), each with one ``error:`` line."""
    from dreamwarp.data.clip import ClipError
    from dreamwarp.learn.runners.on_policy import NonFiniteError

    try:
        runner = start()
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except (ClipError, FileNotFoundError, FileExistsError, ValueError) as e:  # bad input: one line, exit 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    return report(runner)


def stopped(runner, hint: str = "") -> int | None:  # runner: an OnPolicyRunner after learn()
    """None when the run finished; when SIGINT / SIGTERM stopped it, one line (the iteration, where it saved, ``hint``)
    and the exit status 128 + the signal number."""
    if runner.interrupted is None:
        return None
    where = f"; saved {runner.last_saved}" if runner.last_saved is not None else ""
    print(f"{runner.interrupted}: stopped after iteration {runner.iteration}{where}{hint}", file=sys.stderr)
    return 128 + int(signal.Signals[runner.interrupted]) if runner.interrupted in signal.Signals.__members__ else 1


def finished(runner) -> int:  # runner: an OnPolicyRunner after learn()
    """The exit status and last line of a training run (train-teacher, train-student, train-dreamer): 0 and the last
    iteration's statistics, or 128 + the signal number and where it saved when SIGINT / SIGTERM stopped it."""
    from dreamwarp.commands._args import emit

    code = stopped(runner, "; continue with --resume")
    if code is not None:
        return code
    last = runner.history[-1] if runner.history else {}
    emit(f"trained to iteration {runner.iteration}; last: " + ", ".join(f"{k}={v:.4g}" for k, v in sorted(last.items()) if isinstance(v, float)))
    return 0
