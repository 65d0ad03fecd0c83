# SPDX-License-Identifier: MIT
"""``dreamwarp train-teacher``: PPO teacher on HoiEnv (docs/training.md), resumable.

Exit status: 0 trained to the target (or the time limit), 2 bad input (one ``error:`` line: a run
folder that already holds a run, ``--resume`` of a folder without a checkpoint or with flags the saved
run cannot take, unreadable clips), 1 a training failure (a NaN reward term), 128 + the signal number
after SIGINT / SIGTERM stopped it (a checkpoint of the last finished iteration is saved).
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
from pathlib import Path

from dreamwarp.learn.teacher_presets import PRESETS

DEFAULT_PRESET = "tiny"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-teacher", help="train a privileged PPO teacher on HOI clips")
    p.add_argument("--data", default=None, help="clip file or folder (default: the embedded clips)")
    p.add_argument("--assets", default=None, help="object assets folder (objects/<name>/...)")
    p.add_argument("--object", dest="object_name", default=None, help="object to train on (one per teacher: a specialist)")
    p.add_argument("--subject", dest="subjects", action="append", default=None, help="restrict to subject(s), e.g. sub2")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help=f"size and recipe (default: {DEFAULT_PRESET})")
    p.add_argument("--out", required=True, help="run folder: checkpoints, config.json, TensorBoard events")
    p.add_argument("--device", default="cpu", help="cpu, cuda:0, ...")
    p.add_argument("--num-envs", type=int, default=None)
    p.add_argument("--iterations", type=int, default=None, help="total PPO iterations")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--solver", default=None, help="mujoco_warp (default), steel, ...")
    p.add_argument("--mass-scale", dest="object_mass_scale", type=float, default=None, help="object mass x K")
    p.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None,
                   help="torch.compile the env's task terms (default: on for the gpu presets, off for tiny)")
    p.add_argument("--lr", type=float, default=None, help="override the preset's PPO learning rate")
    p.add_argument("--actor-output-gain", type=float, default=None,
                   help="override the scale of the actor's last layer at initialisation (0.01: start at actions ~ 0)")
    p.add_argument("--action-mode", choices=("absolute", "residual"), default=None,
                   help="absolute: B.5 joint-angle targets (default, as InterMimic); residual: targets around the clip's pose")
    p.add_argument("--residual-scale", type=float, default=None, help="residual mode: action scale as a fraction of B.5's")
    p.add_argument("--segments", choices=("whole", "still"), default=None,
                   help="whole clips (default) or only their still phases (root slower than 0.15 m/s for 20+ frames)")
    p.add_argument("--time-limit", dest="time_limit_s", type=float, default=None,
                   help="wall-clock seconds: stop and save a checkpoint after the iteration that passes it")
    p.add_argument("--save-interval", type=int, default=None, help="save a checkpoint every K iterations (default: the preset's)")
    p.add_argument("--save-every", dest="save_every_s", type=float, default=None,
                   help="also save when S seconds passed since the last save (default: 600 for the gpu presets)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its newest good checkpoint, with its saved settings "
                        "(only --iterations, --device, --time-limit, --save-interval, --save-every, --compile may change)")
    p.add_argument("--overwrite", action="store_true",
                   help="--out already holds a run: move it aside to OUT.old-<UTC time> and start a new one")
    p.set_defaults(func=run)


def _given(args: argparse.Namespace) -> dict[str, object]:
    """The run settings given on the command line (dotted TeacherRunConfig fields; None = not given)."""
    absolute = lambda p: None if p is None else str(Path(p).expanduser().absolute())  # noqa: E731
    return {
        "preset": args.preset, "data": absolute(args.data), "assets": absolute(args.assets), "object_name": args.object_name,
        "subjects": args.subjects, "device": args.device, "num_envs": args.num_envs, "iterations": args.iterations, "seed": args.seed,
        "solver": args.solver, "object_mass_scale": args.object_mass_scale, "compile": args.compile, "time_limit_s": args.time_limit_s,
        "action_mode": args.action_mode, "residual_scale": args.residual_scale, "segments": args.segments,
        "save_interval": args.save_interval, "save_every_s": args.save_every_s, "ppo.learning_rate": args.lr,
        "network.actor_output_gain": args.actor_output_gain,
    }


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands._args import emit
    from dreamwarp.data.clip import ClipError
    from dreamwarp.learn.runner import NonFiniteError
    from dreamwarp.learn.teacher import TeacherRunConfig, resume_config, train_teacher

    given = _given(args)
    try:
        if args.resume:
            cfg = resume_config(args.out, given)
        else:
            top = {k: v for k, v in given.items() if "." not in k and k != "preset"}
            cfg = TeacherRunConfig.from_preset(args.preset or DEFAULT_PRESET, **top)
            if args.lr is not None:
                cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, learning_rate=args.lr))
            if args.actor_output_gain is not None:
                cfg = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, actor_output_gain=args.actor_output_gain))
        runner = train_teacher(cfg, args.out, resume=args.resume, overwrite=args.overwrite)
    except NonFiniteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except (ClipError, FileNotFoundError, FileExistsError, ValueError) as e:  # bad input: one line, exit 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    last = runner.history[-1] if runner.history else {}
    if runner.interrupted is not None:
        where = f"; saved {runner.last_saved}" if runner.last_saved is not None else ""
        print(f"{runner.interrupted}: stopped after iteration {runner.iteration}{where}; continue with --resume", file=sys.stderr)
        return 128 + int(signal.Signals[runner.interrupted]) if runner.interrupted in signal.Signals.__members__ else 1
    emit(f"trained to iteration {runner.iteration}; last: " + ", ".join(f"{k}={v:.4g}" for k, v in sorted(last.items()) if isinstance(v, float)))
    return 0
