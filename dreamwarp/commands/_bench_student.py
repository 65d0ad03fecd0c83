# SPDX-License-Identifier: MIT
"""``dreamwarp bench student``: student training throughput and where an iteration's time goes.

Builds the student run of ``--preset`` as ``train-student`` does (:mod:`dreamwarp.learn.runners.student`: the env with
the camera on, the teacher, a new world model trained online, PCG), then:

1. ``train``: whole iterations (rollout of ``horizon`` steps + update) as train-student runs them, unprofiled, as
   env-steps/s;
2. one more iteration with its parts timed (each between device synchronisations, so it runs slower): the env step
   (of which the camera's depth + segmentation rendering), the world model's filter steps, the student's and the
   teacher's forward passes, the update (of which the world model's gradient steps), each as seconds and as a share
   of the profiled iteration.

Without ``--teacher`` the teacher is an untrained network of the teacher preset of the same name and of ``--robot``
(default smplx; the throughput is the same: only its weights differ); with it, the student is the teacher's robot.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from dreamwarp.assets.robots import ROBOT_NAMES
from dreamwarp.commands._args import absolute, device, emit, positive_int
from dreamwarp.commands._bench_train import _sync, _Timer

PARTS = ("env_step", "render", "wm_filter", "student_policy", "teacher_policy", "update", "wm_update")


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("student", help="student training throughput and its split: rendering, world model, policy")
    p.add_argument("--device", default="cpu", type=device)
    p.add_argument("--preset", default=None, help="student preset (default: tiny on CPU, gpu-1k on GPU)")
    p.add_argument("--teacher", default=None, help="teacher checkpoint (default: an untrained teacher network)")
    p.add_argument("--num-envs", type=positive_int, default=None, help="override the preset's env count")
    p.add_argument("--robot", choices=ROBOT_NAMES, default=None,
                   help="the humanoid (default: the --teacher's, else smplx); with --teacher it must be the teacher's")
    p.add_argument("--assets", type=absolute, default=None, help="assets folder (objects, the G1's asset; default: "
                                                                 "the teacher's, else $DREAMWARP_ASSETS or ../shared)")
    p.add_argument("--iterations", type=positive_int, default=None, help="timed iterations (default 2 CPU, 5 GPU)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_student)


def _wrap(obj: Any, name: str, timer: _Timer, label: str) -> None:
    """Time every call of ``obj.name`` under ``label`` (an instance attribute shadows the method)."""
    fn: Callable[..., Any] = getattr(obj, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        with timer(label):
            return fn(*args, **kwargs)

    setattr(obj, name, timed)


def _teacher(preset: str, teacher: str | None, folder: Path, robot: str | None = None, assets: str | None = None) -> str:
    """A teacher checkpoint: the given one, or an untrained teacher network of ``robot`` (default smplx) saved as a
    one-checkpoint run."""
    if teacher is not None:
        return teacher
    from dreamwarp.learn.runners.checkpoint import (
        checkpoint_path,
        save_checkpoint,
        save_config,
    )
    from dreamwarp.learn.runners.teacher import TeacherRunConfig, make_policy
    from dreamwarp.learn.runners.teacher_presets import PRESETS

    cfg = TeacherRunConfig.from_preset(preset if preset in PRESETS else "tiny", object_name="box", robot=robot, assets=assets)
    save_config(folder, cfg)
    path = checkpoint_path(folder, 0)
    save_checkpoint(path, {"iteration": 0, "algorithm": {"policy": make_policy(cfg).state_dict()}, "config": None})
    return str(path)


def run_student(args: argparse.Namespace) -> int:
    from dreamwarp.commands._bench_sim import device_info
    from dreamwarp.learn.algorithms.distillation import TeacherEnsemble
    from dreamwarp.learn.algorithms.student_distillation import StudentDistillation
    from dreamwarp.learn.runners.on_policy import (
        OnPolicyRunner,
        RunnerConfig,
        seed_everything,
    )
    from dreamwarp.learn.runners.student import (
        StudentRunConfig,
        make_train_env,
        resolve_config,
    )
    from dreamwarp.learn.runners.teacher import load_teacher
    from dreamwarp.models.student_policy import StudentPolicy
    from dreamwarp.models.world_model import WorldModel

    is_cuda = torch.device(args.device).type == "cuda"
    preset = args.preset or ("gpu-1k" if is_cuda else "tiny")
    iters = args.iterations or (5 if is_cuda else 2)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = _teacher(preset, absolute(args.teacher), Path(tmp), args.robot, args.assets)
        t0 = time.perf_counter()
        policy_t, tcfg = load_teacher(ckpt, args.device)
        cfg = StudentRunConfig.from_preset(preset, teachers=[ckpt], device=args.device, num_envs=args.num_envs,
                                           robot=args.robot, assets=args.assets,
                                           require_world_model=False)  # timing: a new world model of the preset's
        cfg = resolve_config(cfg, [tcfg])
    seed_everything(cfg.seed)
    env = make_train_env(cfg, [tcfg])
    alg = StudentDistillation(StudentPolicy(cfg.policy), WorldModel(cfg.wm_config), TeacherEnsemble([policy_t]),
                              cfg.algorithm, env.num_envs, env.device)
    build_s = time.perf_counter() - t0
    dev, n, horizon = env.device, env.num_envs, cfg.algorithm.ppo.horizon
    timer = _Timer(dev)
    for obj, name, label in ((env, "step", "env_step"), (env.camera, "render", "render"),
                             (alg.wm, "observe", "wm_filter"), (alg.wm, "peek", "wm_filter"),
                             (alg.policy, "act", "student_policy"), (alg.policy, "value", "student_policy"),
                             (alg.teachers, "act", "teacher_policy"), (alg, "update", "update"),
                             (alg.wm, "update", "wm_update")):
        _wrap(obj, name, timer, label)
    runner = OnPolicyRunner(env, alg, RunnerConfig(num_iterations=10**9, progress_bar=False, tensorboard=False,
                                                   seed=cfg.seed))
    t0 = time.perf_counter()
    runner.learn(1)  # warm-up (kernel loads, first normaliser statistics)
    _sync(dev)
    warmup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    runner.learn(1 + iters)
    _sync(dev)
    it_s = (time.perf_counter() - t0) / iters
    rate = n * horizon / it_s
    timer.enabled = True
    t0 = time.perf_counter()
    runner.learn(2 + iters)
    _sync(dev)
    prof_s = time.perf_counter() - t0
    sec = {k: timer.seconds.get(k, 0.0) for k in PARTS}
    row = {"preset": preset, "robot": cfg.robot, "num_envs": n, "horizon": horizon, "object": env.object_name, "compile": cfg.compile,
           "wm_preset": cfg.wm_config.preset, "iterations_timed": iters, "build_s": round(build_s, 2),
           "warmup_s": round(warmup_s, 2), "iteration_s": round(it_s, 3), "train_env_steps_per_s": round(rate, 2),
           "profiled_iteration_s": round(prof_s, 3), "profile_s": {k: round(v, 3) for k, v in sec.items()},
           "share_of_profiled_iteration": {k: round(v / prof_s, 4) for k, v in sec.items()},
           "wm_updates": int(alg.wm.trainer.updates) if alg.wm.trainer is not None else 0}
    info = device_info(args.device)
    if args.json:
        emit(json.dumps({"bench": "student", **info, "results": [row]}, indent=2))
        return 0
    sh = row["share_of_profiled_iteration"]
    emit(f"bench student on {info['device']} ({info['gpu'] or info['cpu']}): preset {preset}, {n} envs x horizon "
         f"{horizon}, robot {cfg.robot}, object {env.object_name}, world model {row['wm_preset']}")
    emit(f"  train iteration  {rate:>10.2f} env-steps/s ({it_s:.2f} s per iteration, mean of {iters})")
    emit(f"  profiled iteration {prof_s:.2f} s: env step {100 * sh['env_step']:.1f} % (rendering "
         f"{100 * sh['render']:.1f} %), world-model filter {100 * sh['wm_filter']:.1f} %, student policy "
         f"{100 * sh['student_policy']:.1f} %, teacher {100 * sh['teacher_policy']:.1f} %, update "
         f"{100 * sh['update']:.1f} % (world-model steps {100 * sh['wm_update']:.1f} %)")
    return 0

