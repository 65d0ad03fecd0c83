# SPDX-License-Identifier: MIT
"""``dreamwarp bench train``: teacher PPO iterations per second and where an iteration's time goes.

One process builds the teacher run of ``--preset`` (its env, policy and PPO), then measures in turn:

1. ``sim only``: the simulator's control step alone (zero actions, no task terms), the ceiling;
2. ``train``: whole PPO iterations (rollout of ``horizon`` steps + update) as ``train-teacher`` runs
   them, unprofiled, as env-steps/s and as a fraction of the sim-only rate;
3. with ``--profile``: one more iteration split into policy forward, env step (with the env's own
   per-phase split: physics, contact kernels, interaction graph, reference, reward, terminations,
   observation, resets), storage, returns and the update; each part between device
   synchronisations, so the profiled iteration is slower than the unprofiled one;
4. with ``--graph-step``: whole PPO iterations again on the same env with its step captured whole in one CUDA graph
   (``HoiEnvConfig.graph_step``, :mod:`dreamwarp.env.graph_step`), so one run gives the step graph off and on.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import time
from collections.abc import Iterator

import torch

from dreamwarp.commands._args import absolute, assets_near, device, emit, positive_int


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="teacher PPO iteration throughput vs simulator-only, and an iteration profile")
    p.add_argument("--device", default="cpu", type=device)
    p.add_argument("--preset", default=None, help="teacher preset (default: tiny on CPU, gpu-1k on GPU)")
    p.add_argument("--num-envs", type=positive_int, default=None, help="override the preset's env count")
    p.add_argument("--iterations", type=positive_int, default=None, help="timed PPO iterations (default 2 CPU, 5 GPU)")
    p.add_argument("--data", default=None, help="clip file or folder (default: the embedded clips)")
    p.add_argument("--assets", default=None)
    p.add_argument("--object", dest="object_name", default=None, help="object (default: the data's only one; box for the embedded clips)")
    p.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None, help="torch.compile the task terms (default: the preset's)")
    p.add_argument("--profile", action="store_true", help="also split one iteration into its parts")
    p.add_argument("--graph-step", action="store_true",
                   help="then time iterations again with the whole env step in one CUDA graph (off and on in one run)")
    p.add_argument("--log-every", type=positive_int, default=1, help="the runner's statistics to the host every K iterations")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_train)


class _Timer:
    """Seconds per named part, each between device synchronisations."""

    def __init__(self, dev: torch.device) -> None:
        self.dev, self.seconds, self.enabled = dev, {}, False

    @contextlib.contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        if not self.enabled:
            yield
            return
        if self.dev.type == "cuda":
            torch.cuda.synchronize(self.dev)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            if self.dev.type == "cuda":
                torch.cuda.synchronize(self.dev)
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


class _TimedEnv:
    def __init__(self, env, timer: _Timer) -> None:  # noqa: ANN001
        self._env, self._t = env, timer

    def __getattr__(self, name: str):  # noqa: ANN204
        return getattr(self._env, name)

    def step(self, actions: torch.Tensor):  # noqa: ANN201
        with self._t("env_step"):
            return self._env.step(actions)


class _TimedAlg:
    def __init__(self, alg, timer: _Timer) -> None:  # noqa: ANN001
        self._alg, self._t = alg, timer

    def __getattr__(self, name: str):  # noqa: ANN204
        return getattr(self._alg, name)

    def act(self, obs):  # noqa: ANN001, ANN201
        with self._t("policy_act"):
            return self._alg.act(obs)

    def process_env_step(self, *a):  # noqa: ANN002, ANN201
        with self._t("storage"):
            return self._alg.process_env_step(*a)

    def compute_returns(self, obs):  # noqa: ANN001, ANN201
        with self._t("returns"):
            return self._alg.compute_returns(obs)

    def update(self):  # noqa: ANN201
        with self._t("update"):
            return self._alg.update()


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def run_train(args: argparse.Namespace) -> int:
    from dreamwarp.commands._bench_sim import device_info
    from dreamwarp.learn.algorithms.ppo import PPO
    from dreamwarp.learn.runners.on_policy import OnPolicyRunner, RunnerConfig
    from dreamwarp.learn.runners.teacher import TeacherRunConfig, make_env, make_policy

    is_cuda = torch.device(args.device).type == "cuda"
    preset = args.preset or ("gpu-1k" if is_cuda else "tiny")
    object_name = args.object_name or ("box" if args.data is None else None)
    cfg = TeacherRunConfig.from_preset(preset, data=absolute(args.data), assets=assets_near(args.assets, args.data),
                                       object_name=object_name, device=args.device, num_envs=args.num_envs, compile=args.compile)
    iters = args.iterations or (5 if is_cuda else 2)
    t0 = time.perf_counter()
    env = make_env(cfg)
    policy = make_policy(cfg)
    alg = PPO(policy, dataclasses.replace(cfg.ppo, actor_group="teacher"), env.num_envs, env.device)
    build_s = time.perf_counter() - t0
    dev, n, horizon = env.device, env.num_envs, cfg.ppo.horizon

    # 1. the simulator alone (the ceiling): zero actions, no task terms
    zeros = torch.zeros(n, env.num_actions, device=dev)
    for _ in range(3):
        env.sim.step(zeros)
    _sync(dev)
    sim_steps = max(horizon, 10)
    t0 = time.perf_counter()
    for _ in range(sim_steps):
        env.sim.step(zeros)
    _sync(dev)
    sim_rate = n * sim_steps / (time.perf_counter() - t0)

    # 2. whole PPO iterations as train-teacher runs them
    timer = _Timer(dev)
    runner = OnPolicyRunner(_TimedEnv(env, timer), _TimedAlg(alg, timer),
                            RunnerConfig(num_iterations=10**9, progress_bar=False, tensorboard=False, seed=cfg.seed,
                                         log_every=args.log_every))
    t0 = time.perf_counter()
    runner.learn(1)  # warm-up: JIT, graph capture, torch.compile
    _sync(dev)
    warmup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    runner.learn(1 + iters)
    _sync(dev)
    it_s = (time.perf_counter() - t0) / iters
    train_rate = n * horizon / it_s
    row = {"preset": preset, "num_envs": n, "horizon": horizon, "object": env.object_name, "compile": cfg.compile,
           "build_s": round(build_s, 2), "warmup_s": round(warmup_s, 2), "iteration_s": round(it_s, 4),
           "sim_only_env_steps_per_s": round(sim_rate, 1), "train_env_steps_per_s": round(train_rate, 1),
           "train_over_sim": round(train_rate / sim_rate, 4),
           "collect_s": round(runner.history[-1]["perf/collect_s"], 4), "update_s": round(runner.history[-1]["perf/update_s"], 4)}

    # 3. one profiled iteration
    if args.profile:
        timer.enabled = True
        env.timer.reset()
        env.timer.enabled = True
        t0 = time.perf_counter()
        runner.learn(2 + iters)
        _sync(dev)
        row["profiled_iteration_s"] = round(time.perf_counter() - t0, 4)
        timer.enabled = env.timer.enabled = False
        row["profile_s"] = {k: round(v, 4) for k, v in sorted(timer.seconds.items(), key=lambda kv: -kv[1])}
        row["env_step_phases_ms"] = {k: round(v, 3) for k, v in sorted(env.timer.per_step_ms(horizon).items(), key=lambda kv: -kv[1])}

    # 4. the same iterations with the env step in one CUDA graph
    if args.graph_step:
        row["graph_step"] = _graph_step_iterations(runner, env, iters, sim_rate)
    info = device_info(args.device)
    if args.json:
        emit(json.dumps({"bench": "train", **info, "results": [row]}, indent=2))
        return 0
    emit(f"bench train on {info['device']} ({info['gpu'] or info['cpu']}): preset {preset}, {n} envs x horizon {horizon}, "
         f"object {env.object_name}, compile {cfg.compile}")
    emit(f"  simulator only     {sim_rate:>12.1f} env-steps/s")
    emit(f"  PPO iteration      {train_rate:>12.1f} env-steps/s ({100 * train_rate / sim_rate:.1f} % of sim only; "
         f"{it_s:.3f} s per iteration: collect {row['collect_s']:.3f} s, update {row['update_s']:.3f} s)")
    if args.profile:
        emit(f"  profiled iteration {row['profiled_iteration_s']:.3f} s: " + ", ".join(f"{k} {v:.3f} s" for k, v in row["profile_s"].items()))
        emit("  env step phases (ms per step): " + ", ".join(f"{k} {v}" for k, v in row["env_step_phases_ms"].items()))
    if args.graph_step:
        g = row["graph_step"]
        state = "captured" if g["captured"] else f"not captured ({g['failed'] or 'CPU: the static-buffer path, eager'})"
        emit(f"  graph step         {g['train_env_steps_per_s']:>12.1f} env-steps/s ({100 * g['train_over_sim']:.1f} % of sim only; "
             f"{g['iteration_s']:.3f} s per iteration: collect {g['collect_s']:.3f} s, update {g['update_s']:.3f} s); {state}")
    return 0


def _graph_step_iterations(runner, env, iters: int, sim_rate: float) -> dict:  # noqa: ANN001
    """Attach a :class:`GraphStep` to the runner's env and time ``iters`` PPO iterations after one warm-up iteration
    (two eager steps, the capture, replays)."""
    from dreamwarp.env.graph_step import GraphStep

    if not hasattr(env, "graph_step"):
        raise SystemExit(f"--graph-step needs a HoiEnv, the preset built a {type(env).__name__}")
    env.graph_step = GraphStep(env)
    dev = env.device
    t0 = time.perf_counter()
    runner.learn(runner.iteration + 1)
    _sync(dev)
    warmup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    runner.learn(runner.iteration + iters)
    _sync(dev)
    it_s = (time.perf_counter() - t0) / iters
    rate = env.num_envs * runner.alg.horizon / it_s
    return {"captured": env.graph_step.graph is not None, "failed": env.graph_step.failed, "warmup_s": round(warmup_s, 2),
            "iteration_s": round(it_s, 4), "train_env_steps_per_s": round(rate, 1), "train_over_sim": round(rate / sim_rate, 4),
            "collect_s": round(runner.history[-1]["perf/collect_s"], 4), "update_s": round(runner.history[-1]["perf/update_s"], 4)}
