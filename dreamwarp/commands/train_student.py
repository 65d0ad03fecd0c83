# SPDX-License-Identifier: MIT
"""``dreamwarp train-student``: the DreamMimic vision student (STUDENT.md 6.1-6.7), resumable.

    dreamwarp train-student --teacher T/model_000500.pt [--teacher T2/...] [--world-model WM_RUN] --preset tiny|gpu-1k|[BASE/]ABLATION
                            --device D --out RUN [--data D --assets A --object O] [--time-limit S] [--resume]
                            [--overwrite] [--schedule pcg|anneal|fixed] [--wm online|frozen]
                            [--features wm|resnet18|cnn|vit] [--signal dagger+rl|dagger|rl]
                            [--reference mocap|retarget [--reference-data RETARGET_DIR]] [--robot smplx|g1|g1-nohands]

RUN gets ``model_<iteration>.pt``, ``config.json``, ``metrics.jsonl`` and TensorBoard events as train-teacher's
(:func:`dreamwarp.learn.runners.student.train_student` on the same runner, folder rules and resume checks). Exit status:
0 trained to the target (or the time limit), 2 bad input (one ``error:`` line), 1 a training failure (a NaN reward
term or loss), 128 + the signal number after SIGINT / SIGTERM stopped it (a checkpoint of the last finished iteration
is saved).

The student's robot is its teachers' (``--teacher`` runs of ``train-teacher --robot``); teachers of different robots
are refused, and ``--robot`` (optional) must name theirs.
"""

from __future__ import annotations

import argparse
import sys

from dreamwarp.commands._config_flags import defer_flags, flag_name

DEFAULT_PRESET = "tiny"


def _flags() -> list:
    """train-student's config flags (StudentRunConfig fields; names from student_run.FLAGS, help from the fields'
    comments unless given here)."""
    from dreamwarp.assets.robots import ROBOT_NAMES
    from dreamwarp.commands._args import (
        absolute,
        device,
        nonneg_float,
        positive_float,
        positive_int,
    )
    from dreamwarp.commands._config_flags import Flag
    from dreamwarp.commands.presets import student_preset_name
    from dreamwarp.data.segments import SEGMENT_MODES
    from dreamwarp.learn.algorithms.pcg import PCG_MODES
    from dreamwarp.learn.algorithms.student_distillation import SIGNALS
    from dreamwarp.learn.runners.reference import REFERENCES
    from dreamwarp.learn.runners.student import STUDENT_PRESETS, WM_MODES
    from dreamwarp.models.image_encoders import FEATURES
    from dreamwarp.models.wm_config import PRESETS as WM_PRESETS

    return [
        Flag("teachers", type=absolute, help="teacher checkpoint model_<it>.pt or its run folder (repeat: one per "
                                             "object or subject; each gets its own env group)"),
        Flag("world_model", type=absolute, help="train-wm run folder to warm-start the world model from (default: a new "
                                                "one of --wm-preset, trained online)"),
        Flag("wm_preset", choices=sorted(WM_PRESETS), help="preset of a new world model (default: the preset's)"),
        Flag("wm_mode", choices=WM_MODES, help="online: the world model keeps training on the student's experience "
                                               "(default); frozen: it only filters"),
        Flag("algorithm.pcg.mode", choices=PCG_MODES, help="teacher/student roles: pcg (performance-conditioned "
                                                          "guidance, default), anneal (naive annealing), fixed"),
        Flag("features", choices=FEATURES, help="the policy's features: wm (the world model's, default) or a direct "
                                                "image encoder trained with the policy (resnet18, cnn, vit; baselines)"),
        Flag("algorithm.signal", choices=SIGNALS, help="training signal: dagger+rl (default), dagger (action matching "
                                                       "only, no PPO), rl (PPO on the task reward only, no teacher)"),
        Flag("reference", choices=REFERENCES, help="the clips the student tracks and is scored against: mocap (the "
                                                    "data's, default) or retarget (the teachers' corrected states, "
                                                    "dreamwarp retarget; made into RUN/reference/ unless "
                                                    "--reference-data names them)"),
        Flag("reference_data", type=absolute, help="folder of retargeted clips (dreamwarp retarget --out) for "
                                                   "--reference retarget"),
        Flag("data", type=absolute), Flag("assets", type=absolute), Flag("scene", type=absolute), Flag("object_name"),
        Flag("subjects"),
        Flag("robot", choices=ROBOT_NAMES, help="the humanoid: the teachers' (default); given, it must be theirs"),
        Flag("preset", type=student_preset_name, help=f"size and recipe: {', '.join(STUDENT_PRESETS)} or an ablation / "
                                                      "baseline of train/presets.py on its base (NAME) or another "
                                                      f"(tiny/NAME); dreamwarp presets lists them (default: "
                                                      f"{DEFAULT_PRESET})"),
        Flag("device", type=device, default="cpu"),
        Flag("num_envs", type=positive_int), Flag("iterations", type=positive_int), Flag("seed"),
        Flag("object_mass_scale", type=positive_float), Flag("episode_length", type=positive_int),
        Flag("compile", help="torch.compile the env's task terms (default: on for gpu-1k, off for tiny)"),
        Flag("algorithm.ppo.learning_rate", type=positive_float, help="override the preset's learning rate"),
        Flag("init.student_only", help="only student-driven episodes update the reference buffer (PSI, STUDENT.md "
                                       "6.7; default on); --no-psi-student-only lets every episode update it"),
        Flag("segments", choices=SEGMENT_MODES, help="whole clips (default) or only their still phases"),
        Flag("time_limit_s", type=nonneg_float,
             help="wall-clock seconds: stop and save a checkpoint after the iteration that passes it"),
        Flag("save_interval", type=positive_int, help="save a checkpoint every K iterations (default: the preset's)"),
        Flag("save_every_s", type=nonneg_float,
             help="also save when S seconds passed since the last save (default: 600 for gpu-1k)"),
    ]


def _add_flags(p: argparse.ArgumentParser) -> None:
    from dreamwarp.commands._config_flags import add_config_flags
    from dreamwarp.learn.runners.student import FLAGS, RESUMABLE, StudentRunConfig

    add_config_flags(p, StudentRunConfig, _flags(), names=FLAGS)
    may_change = ", ".join(flag_name(k, FLAGS) for k in RESUMABLE)
    p.add_argument("--resume", action="store_true",
                   help=f"continue the run in --out from its newest good checkpoint, with its saved settings (only "
                        f"{may_change} may change)")
    p.add_argument("--overwrite", action="store_true",
                   help="--out already holds a run: move it aside to OUT.old-<UTC time> and start a new one")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-student", help="train the vision student (DAgger + PCG + world model) from teachers")
    p.add_argument("--out", required=True, help="run folder: checkpoints, config.json, metrics.jsonl, TensorBoard events")
    defer_flags(p, _add_flags)  # StudentRunConfig's module imports the simulator: only when train-student runs
    p.set_defaults(func=run)


def run_config(args: argparse.Namespace):  # -> StudentRunConfig
    """The run's config from the parsed flags: the preset with the given settings, or with ``--resume`` the saved
    run's (:func:`~dreamwarp.learn.runners.teacher.resume_config` refuses flags it cannot honour). Each ``--teacher`` is
    checked (a teacher run's checkpoint, or its folder: its newest) before anything is built."""
    from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
    from dreamwarp.commands._config_flags import overrides_from_args
    from dreamwarp.commands.presets import student_config
    from dreamwarp.config_io import replace_fields
    from dreamwarp.learn.runners.student import (
        FLAGS,
        PATH_FIELDS,
        RESUMABLE,
        StudentRunConfig,
    )
    from dreamwarp.learn.runners.teacher import resume_config

    given = overrides_from_args(args, StudentRunConfig)  # dotted StudentRunConfig fields given on the command line
    if "teachers" in given:
        given["teachers"] = [str(resolve_policy_checkpoint(t, "--teacher").absolute()) for t in given["teachers"]]
    if args.resume:
        return resume_config(args.out, given, cls=StudentRunConfig, resumable=RESUMABLE, flags=FLAGS,
                             path_fields=PATH_FIELDS)
    top = {k: v for k, v in given.items() if "." not in k and k != "preset"}
    cfg = student_config(given.get("preset", DEFAULT_PRESET), **top)  # a student preset or an ablation of one
    return replace_fields(cfg, {k: v for k, v in given.items() if "." in k})


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands.train_teacher import finished
    from dreamwarp.data.clip import ClipError
    from dreamwarp.learn.runners.on_policy import NonFiniteError
    from dreamwarp.learn.runners.student import train_student

    try:
        cfg = run_config(args)
        runner = train_student(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except (ClipError, FileNotFoundError, FileExistsError, ValueError) as e:  # bad input: one line, exit 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    return finished(runner)
