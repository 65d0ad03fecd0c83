# SPDX-License-Identifier: MIT
"""``dreamwarp train-student``: the DreamMimic vision student (docs/student.md), resumable.

    dreamwarp train-student --teacher T/model_000500.pt [--teacher T2/...] [--world-model WM_RUN] --preset tiny|gpu-1k|[BASE/]ABLATION
                            --device D --out RUN [--data D --assets A --object O] [--time-limit S] [--resume]
                            [--overwrite] [--schedule pcg|anneal|fixed] [--wm online|frozen]
                            [--features wm|resnet18|cnn|vit] [--signal dagger+rl|dagger|rl]
                            [--reference mocap|retarget [--reference-data RETARGET_DIR]] [--robot ROBOT]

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

from dreamwarp.commands._config_flags import defer_flags

DEFAULT_PRESET = "tiny"


def _flags() -> list:
    """train-student's config flags (StudentRunConfig fields; names from student_run.FLAGS, help from the fields'
    comments unless given here)."""
    from dreamwarp.assets.robots import ROBOT_NAMES
    from dreamwarp.commands._args import absolute, positive_float, positive_int
    from dreamwarp.commands._config_flags import Flag, run_flags, size_flags, task_flags
    from dreamwarp.commands.presets import student_preset_name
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
        Flag("require_world_model", help="refuse to start without --world-model (default: on for gpu-1k and its "
                                         "rows that warm-start, the paper's recipe); --no-require-world-model "
                                         "trains a new world model from scratch"),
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
                                                    "data's; the tiny default) or retarget (the teachers' corrected "
                                                    "states, dreamwarp retarget; the gpu-1k default; made into "
                                                    "RUN/reference/ unless --reference-data names them; the teachers "
                                                    "still observe the MoCap clips, docs/reference.md)"),
        Flag("reference_data", type=absolute, help="retargeted clips for --reference retarget: a dreamwarp retarget "
                                                   "--out folder or InterMimic's OMOMO_retarget set (detected)"),
        *task_flags(),
        Flag("robot", choices=ROBOT_NAMES, help="the humanoid: the teachers' (default); given, it must be theirs"),
        Flag("preset", type=student_preset_name, help=f"size and recipe: {', '.join(STUDENT_PRESETS)} or an ablation / "
                                                      "baseline of train/presets.py on its base (NAME) or another "
                                                      f"(tiny/NAME); dreamwarp presets lists them (default: "
                                                      f"{DEFAULT_PRESET})"),
        *size_flags(),
        Flag("object_mass_scale", type=positive_float), Flag("episode_length", type=positive_int),
        Flag("compile", help="torch.compile the env's task terms (default: on for gpu-1k, off for tiny)"),
        Flag("algorithm.ppo.learning_rate", type=positive_float, help="override the preset's learning rate"),
        Flag("init.student_only", help="only student-driven episodes update the reference buffer (PSI, the student "
                                       "curriculum; default on); --no-psi-student-only lets every episode update it"),
        *run_flags(),
    ]


def _add_flags(p: argparse.ArgumentParser) -> None:
    from dreamwarp.commands._config_flags import add_run_flags
    from dreamwarp.learn.runners.student import FLAGS, RESUMABLE, StudentRunConfig

    add_run_flags(p, StudentRunConfig, _flags(), names=FLAGS, resumable=RESUMABLE)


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
    from dreamwarp.commands._config_flags import overrides_from_args, run_config_from_args
    from dreamwarp.commands.presets import student_config
    from dreamwarp.learn.runners.student import (
        FLAGS,
        PATH_FIELDS,
        RESUMABLE,
        StudentRunConfig,
    )

    given = overrides_from_args(args, StudentRunConfig)  # dotted StudentRunConfig fields given on the command line
    if "teachers" in given:
        given["teachers"] = [str(resolve_policy_checkpoint(t, "--teacher").absolute()) for t in given["teachers"]]
    return run_config_from_args(args, StudentRunConfig, DEFAULT_PRESET, names=FLAGS, path_fields=PATH_FIELDS,
                                resumable=RESUMABLE, given=given,
                                from_preset=student_config)  # a student preset or an ablation of one


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands.train_teacher import train_and_report
    from dreamwarp.learn.runners.student import train_student

    return train_and_report(args, run_config, train_student)
