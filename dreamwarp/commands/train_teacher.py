# SPDX-License-Identifier: MIT
"""``dreamwarp train-teacher``: PPO teacher on HoiEnv (docs/training.md), resumable."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from dreamwarp.learn.teacher_presets import PRESETS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-teacher", help="train a privileged PPO teacher on HOI clips")
    p.add_argument("--data", default=None, help="clip file or folder (default: the embedded clips)")
    p.add_argument("--assets", default=None, help="object assets folder (objects/<name>/...)")
    p.add_argument("--object", dest="object_name", default=None, help="object to train on (one per teacher: a specialist)")
    p.add_argument("--subject", dest="subjects", action="append", default=None, help="restrict to subject(s), e.g. sub2")
    p.add_argument("--preset", default="tiny", choices=sorted(PRESETS))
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
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.data.clip import ClipError
    from dreamwarp.learn.teacher import TeacherRunConfig, train_teacher

    cfg = TeacherRunConfig.from_preset(
        args.preset, data=args.data, assets=args.assets, object_name=args.object_name, subjects=args.subjects,
        device=args.device, num_envs=args.num_envs, iterations=args.iterations, seed=args.seed, solver=args.solver,
        object_mass_scale=args.object_mass_scale, compile=args.compile, time_limit_s=args.time_limit_s,
        action_mode=args.action_mode, residual_scale=args.residual_scale, segments=args.segments,
    )
    if args.lr is not None:
        cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, learning_rate=args.lr))
    if args.actor_output_gain is not None:
        cfg = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, actor_output_gain=args.actor_output_gain))
    try:
        runner = train_teacher(cfg, args.out, resume=args.resume)
    except (ClipError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    last = runner.history[-1] if runner.history else {}
    print(f"trained to iteration {runner.iteration}; last: " + ", ".join(f"{k}={v:.4g}" for k, v in sorted(last.items()) if isinstance(v, float)))
    return 0
