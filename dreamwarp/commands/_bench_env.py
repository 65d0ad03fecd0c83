# SPDX-License-Identifier: MIT
"""``dreamwarp bench env``: HoiEnv throughput (the full task step, not only physics) and where it goes.

For each ``--num-envs`` count: env-steps/s of ``HoiEnv.step`` (physics, contact features,
interaction graph, reference, reward, terminations, observation groups, masked resets) with the
actions of a fixed random linear policy around zero, and, with ``--profile``, the milliseconds of
each phase of a step (each phase between device synchronisations, see
:class:`dreamwarp.tasks.phase_timer.PhaseTimer`). The physics-only figure of ``bench sim`` on the
same machine is the baseline: the difference is the task's overhead. With ``--graph-step`` the same env is then
timed again with its whole step in one CUDA graph (``HoiEnvConfig.graph_step``): off and on in one run.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import torch
import warp as wp

from dreamwarp.commands._args import assets_near, device, emit, positive_int
from dreamwarp.commands._bench_sim import _sync, device_info

log = logging.getLogger(__name__)


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("env", help="HoiEnv step throughput (task + physics) and a per-phase profile")
    p.add_argument("--device", default="cpu", type=device)
    p.add_argument("--num-envs", type=positive_int, nargs="+", default=None, help="env counts (default: 16 on CPU, 1024 4096 on GPU)")
    p.add_argument("--steps", type=positive_int, default=None, help="timed steps per count (default 10 CPU, 100 GPU)")
    p.add_argument("--data", default=None, help="clip file or folder (default: the embedded clips)")
    p.add_argument("--assets", default=None)
    p.add_argument("--object", dest="object_name", default="box")
    p.add_argument("--groups", nargs="+", default=["teacher"], help="observation groups (teacher, proprio, goal, privileged)")
    p.add_argument("--camera", action="store_true", help="also render the image group every step")
    p.add_argument("--compile", action="store_true", help="torch.compile the task terms (HoiEnvConfig.compile)")
    p.add_argument("--profile", action="store_true", help="also time each phase of a step")
    p.add_argument("--graph-step", action="store_true", help="then time the step again captured whole in one CUDA graph")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_env)


def run_env(args: argparse.Namespace) -> int:
    from dreamwarp.data.dataset import load_clips
    from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig

    wp.config.log_level = wp.LOG_WARNING
    is_cuda = wp.get_device(args.device).is_cuda
    counts = args.num_envs or ([1024, 4096] if is_cuda else [16])
    steps = args.steps or (100 if is_cuda else 10)
    clips = load_clips(args.data).clips
    info = device_info(args.device)
    rows = []
    for n in counts:
        t0 = time.perf_counter()
        env = HoiEnv(HoiEnvConfig(num_envs=n, device=args.device, object_name=args.object_name, groups=tuple(args.groups),
                                  camera=args.camera, compile=args.compile), clips, assets_dir=assets_near(args.assets, args.data))
        obs = env.reset()
        build_s = time.perf_counter() - t0
        dev = env.device
        gen = torch.Generator(device=dev).manual_seed(0)
        d_obs = obs["teacher"].shape[1] if "teacher" in obs else next(iter(obs.values())).flatten(1).shape[1]
        w = 1e-3 * torch.randn(d_obs, env.num_actions, generator=gen, device=dev)

        def act(o: dict[str, torch.Tensor]) -> torch.Tensor:
            x = o["teacher"] if "teacher" in o else next(iter(o.values())).flatten(1)
            return torch.tanh(x @ w)

        t0 = time.perf_counter()
        for _ in range(3):  # JIT, graph capture, torch.compile
            obs, *_ = env.step(act(obs))
        _sync(args.device)
        warmup_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        dones = torch.zeros((), device=dev)
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(act(obs))
            dones += (term | trunc).sum()
        _sync(args.device)
        dt = (time.perf_counter() - t0) / steps
        row = {"num_envs": n, "object": env.object_name, "groups": list(args.groups), "camera": args.camera, "compile": args.compile,
               "steps": steps, "build_s": round(build_s, 2), "warmup_s": round(warmup_s, 2), "step_ms": 1e3 * dt, "env_steps_per_s": n / dt,
               "resets_per_step": float(dones) / steps}
        if args.profile:
            env.timer.reset()
            env.timer.enabled = True
            profiled = max(3, steps // 4)
            for _ in range(profiled):
                obs, *_ = env.step(act(obs))
            env.timer.enabled = False
            phases = env.timer.per_step_ms(profiled)
            row["profile_ms"] = {k: round(v, 3) for k, v in sorted(phases.items(), key=lambda kv: -kv[1])}
            row["profiled_step_ms"] = round(sum(phases.values()), 3)
        if args.graph_step:
            row["graph_step"] = _graph_step_rate(env, act, obs, steps, args.device)
        rows.append(row)
        if not args.json:
            _print_row(row, info if len(rows) == 1 else None)
        del env
        torch.cuda.empty_cache() if is_cuda else None
    if args.json:
        emit(json.dumps({"bench": "env", **info, "results": rows}, indent=2))
    return 0


def _graph_step_rate(env, act, obs, steps: int, dev: str) -> dict:  # noqa: ANN001
    """Attach a :class:`GraphStep` to ``env`` and time ``steps`` steps after three warm-up steps (two eager, the
    capture)."""
    from dreamwarp.env.graph_step import GraphStep

    env.graph_step = GraphStep(env)
    t0 = time.perf_counter()
    for _ in range(3):
        obs, *_ = env.step(act(obs))
    _sync(dev)
    warmup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, *_ = env.step(act(obs))
    _sync(dev)
    dt = (time.perf_counter() - t0) / steps
    g = env.graph_step
    return {"captured": g.graph is not None, "failed": g.failed, "warmup_s": round(warmup_s, 2), "step_ms": 1e3 * dt,
            "env_steps_per_s": env.num_envs / dt}


def _print_row(row: dict, info: dict | None) -> None:
    if info is not None:
        emit(f"bench env on {info['device']} ({info['gpu'] or info['cpu']})")
        emit(f"{'envs':>6} {'env-steps/s':>12} {'step ms':>9} {'resets/step':>11} {'build s':>8}")
    emit(f"{row['num_envs']:>6} {row['env_steps_per_s']:>12.1f} {row['step_ms']:>9.2f} {row['resets_per_step']:>11.2f} {row['build_s']:>8.2f}")
    if "profile_ms" in row:
        emit(f"        profile (ms, sum {row['profiled_step_ms']}): " + ", ".join(f"{k} {v}" for k, v in row["profile_ms"].items()))
    if "graph_step" in row:
        g = row["graph_step"]
        state = "captured" if g["captured"] else f"not captured ({g['failed'] or 'CPU: the static-buffer path, eager'})"
        emit(f"        graph step: {g['env_steps_per_s']:.1f} env-steps/s, {g['step_ms']:.2f} ms per step; {state}")
