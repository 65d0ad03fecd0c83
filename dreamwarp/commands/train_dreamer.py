# SPDX-License-Identifier: MIT
"""``dreamwarp train-dreamer``: the single-stage Dreamer baseline (docs/student.md#dreamer-baseline), resumable.

    dreamwarp train-dreamer --preset tiny|gpu-1k --device D --out RUN [--data D --assets A --object O]
                            [--train-ratio R] [--time-limit S] [--resume] [--overwrite]

The RSSM and a DreamerV3 actor-critic trained in imagination on the task reward, no teacher, from HoiEnv's proprio,
goal and depth + segmentation images (:func:`dreamwarp.learn.runners.dreamer.train_dreamer`). RUN is laid out as a
teacher run's; ``dreamwarp eval`` takes its checkpoints. Exit status as train-teacher's: 0 trained to the target (or
the time limit), 2 bad input (one ``error:`` line), 1 a training failure (a NaN reward term or loss), 128 + the signal
number after SIGINT / SIGTERM stopped it (a checkpoint of the last finished iteration is saved).
"""

from __future__ import annotations

import argparse

from dreamwarp.commands._config_flags import defer_flags

DEFAULT_PRESET = "tiny"


def _flags() -> list:
    """train-dreamer's config flags (DreamerRunConfig fields; names from dreamer_run.FLAGS)."""
    from dreamwarp.commands._args import nonneg_float, positive_float, positive_int
    from dreamwarp.commands._config_flags import Flag, run_flags, size_flags, task_flags
    from dreamwarp.learn.runners.dreamer import DREAMER_PRESETS
    from dreamwarp.models.wm_config import PRESETS as WM_PRESETS

    return [
        *task_flags(),
        Flag("preset", choices=sorted(DREAMER_PRESETS), help=f"size and recipe (default: {DEFAULT_PRESET})"),
        Flag("wm_preset", choices=sorted(WM_PRESETS), help="world-model preset (default: the preset's)"),
        *size_flags(),
        Flag("solver"), Flag("object_mass_scale", type=positive_float), Flag("episode_length", type=positive_int),
        Flag("compile", help="torch.compile the env's task terms (default: on for gpu-1k, off for tiny)"),
        Flag("replay.train_ratio", type=nonneg_float,
             help="replayed sequence-steps per env-step (default: the preset's; v1 dmc uses 512)"),
        *run_flags(),
    ]


def _add_flags(p: argparse.ArgumentParser) -> None:
    from dreamwarp.commands._config_flags import add_run_flags
    from dreamwarp.learn.runners.dreamer import FLAGS, RESUMABLE, DreamerRunConfig

    add_run_flags(p, DreamerRunConfig, _flags(), names=FLAGS, resumable=RESUMABLE)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-dreamer", help="train the single-stage Dreamer baseline (RSSM + imagination actor-critic, "
                                             "no teacher)")
    p.add_argument("--out", required=True, help="run folder: checkpoints, config.json, metrics.jsonl, TensorBoard events")
    defer_flags(p, _add_flags)  # DreamerRunConfig's module imports the simulator: only when train-dreamer runs
    p.set_defaults(func=run)


def run_config(args: argparse.Namespace):  # -> DreamerRunConfig
    """The run's config from the parsed flags: the preset with the given settings, or with ``--resume`` the saved
    run's (:func:`~dreamwarp.learn.runners.teacher.resume_config` refuses flags it cannot honour)."""
    from dreamwarp.commands._config_flags import run_config_from_args
    from dreamwarp.learn.runners.dreamer import FLAGS, PATH_FIELDS, RESUMABLE, DreamerRunConfig

    return run_config_from_args(args, DreamerRunConfig, DEFAULT_PRESET, names=FLAGS, path_fields=PATH_FIELDS,
                                resumable=RESUMABLE)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands.train_teacher import train_and_report
    from dreamwarp.learn.runners.dreamer import train_dreamer

    return train_and_report(args, run_config, train_dreamer)
