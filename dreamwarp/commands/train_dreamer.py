# SPDX-License-Identifier: MIT
"""``dreamwarp train-dreamer``: the single-stage Dreamer baseline (STUDENT.md 6.8 b), resumable.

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
import sys

from dreamwarp.commands._config_flags import defer_flags, flag_name

DEFAULT_PRESET = "tiny"


def _flags() -> list:
    """train-dreamer's config flags (DreamerRunConfig fields; names from dreamer_run.FLAGS)."""
    from dreamwarp.commands._args import (
        absolute,
        device,
        nonneg_float,
        positive_float,
        positive_int,
    )
    from dreamwarp.commands._config_flags import Flag
    from dreamwarp.data.segments import SEGMENT_MODES
    from dreamwarp.learn.runners.dreamer import DREAMER_PRESETS
    from dreamwarp.models.wm_config import PRESETS as WM_PRESETS

    return [
        Flag("data", type=absolute), Flag("assets", type=absolute), Flag("scene", type=absolute), Flag("object_name"),
        Flag("subjects"),
        Flag("preset", choices=sorted(DREAMER_PRESETS), help=f"size and recipe (default: {DEFAULT_PRESET})"),
        Flag("wm_preset", choices=sorted(WM_PRESETS), help="world-model preset (default: the preset's)"),
        Flag("device", type=device, default="cpu"),
        Flag("num_envs", type=positive_int), Flag("iterations", type=positive_int), Flag("seed"),
        Flag("solver"), Flag("object_mass_scale", type=positive_float), Flag("episode_length", type=positive_int),
        Flag("compile", help="torch.compile the env's task terms (default: on for gpu-1k, off for tiny)"),
        Flag("replay.train_ratio", type=nonneg_float,
             help="replayed sequence-steps per env-step (default: the preset's; v1 dmc uses 512)"),
        Flag("segments", choices=SEGMENT_MODES, help="whole clips (default) or only their still phases"),
        Flag("time_limit_s", type=nonneg_float,
             help="wall-clock seconds: stop and save a checkpoint after the iteration that passes it"),
        Flag("save_interval", type=positive_int, help="save a checkpoint every K iterations (default: the preset's)"),
        Flag("save_every_s", type=nonneg_float,
             help="also save when S seconds passed since the last save (default: 600 for gpu-1k)"),
    ]


def _add_flags(p: argparse.ArgumentParser) -> None:
    from dreamwarp.commands._config_flags import add_config_flags
    from dreamwarp.learn.runners.dreamer import FLAGS, RESUMABLE, DreamerRunConfig

    add_config_flags(p, DreamerRunConfig, _flags(), names=FLAGS)
    may_change = ", ".join(flag_name(k, FLAGS) for k in RESUMABLE)
    p.add_argument("--resume", action="store_true",
                   help=f"continue the run in --out from its newest good checkpoint, with its saved settings (only "
                        f"{may_change} may change)")
    p.add_argument("--overwrite", action="store_true",
                   help="--out already holds a run: move it aside to OUT.old-<UTC time> and start a new one")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-dreamer", help="train the single-stage Dreamer baseline (RSSM + imagination actor-critic, "
                                             "no teacher)")
    p.add_argument("--out", required=True, help="run folder: checkpoints, config.json, metrics.jsonl, TensorBoard events")
    defer_flags(p, _add_flags)  # DreamerRunConfig's module imports the simulator: only when train-dreamer runs
    p.set_defaults(func=run)


def run_config(args: argparse.Namespace):  # -> DreamerRunConfig
    """The run's config from the parsed flags: the preset with the given settings, or with ``--resume`` the saved
    run's (:func:`~dreamwarp.learn.runners.teacher.resume_config` refuses flags it cannot honour)."""
    from dreamwarp.commands._config_flags import overrides_from_args
    from dreamwarp.config_io import replace_fields
    from dreamwarp.learn.runners.dreamer import (
        FLAGS,
        PATH_FIELDS,
        RESUMABLE,
        DreamerRunConfig,
    )
    from dreamwarp.learn.runners.teacher import resume_config

    given = overrides_from_args(args, DreamerRunConfig)
    if args.resume:
        return resume_config(args.out, given, cls=DreamerRunConfig, resumable=RESUMABLE, flags=FLAGS,
                             path_fields=PATH_FIELDS)
    top = {k: v for k, v in given.items() if "." not in k and k != "preset"}
    cfg = DreamerRunConfig.from_preset(given.get("preset", DEFAULT_PRESET), **top)
    return replace_fields(cfg, {k: v for k, v in given.items() if "." in k})


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands.train_teacher import finished
    from dreamwarp.data.clip import ClipError
    from dreamwarp.learn.runners.dreamer import train_dreamer
    from dreamwarp.learn.runners.on_policy import NonFiniteError

    try:
        cfg = run_config(args)
        runner = train_dreamer(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except (ClipError, FileNotFoundError, FileExistsError, ValueError) as e:  # bad input: one line, exit 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    return finished(runner)
