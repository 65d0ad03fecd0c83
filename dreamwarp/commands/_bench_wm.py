# SPDX-License-Identifier: MIT
"""``dreamwarp bench wm``: world-model training throughput and online filtering cost, per preset.

* train: one full update (normaliser update, loss over a [L, B] batch, backward, clip, Adam step) on a fixed
  synthetic batch at the preset's dims; sequence-steps/s = B x L x updates / s.
* filter: one :class:`WorldModelFilter` step (encoder + posterior + heads -> phi) for ``--filter-envs`` envs;
  env-steps/s = envs x steps / s.

With ``--compile on`` (or ``both``) the loss is wrapped in torch.compile; its compile time is reported apart
(``first s``) and kept out of the throughput. Throughput = median of three timed batches of ``--steps`` calls
each, after ``--warmup`` untimed calls, with device synchronisation around every batch; with ``both`` the eager
and compiled batches take turns, so a change of machine load hits both alike.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any, Callable

import torch

from dreamwarp.commands._args import device, emit, positive_int
from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
from dreamwarp.learn.world_model.trainer import WMTrainer, WorldModelFilter
from dreamwarp.models.wm_config import PRESETS, preset
from dreamwarp.models.world_model import WorldModel


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("wm", help="world-model training throughput (sequence-steps/s) and filter cost")
    p.add_argument("--presets", nargs="+", default=["default"], choices=sorted(PRESETS))
    p.add_argument("--device", default="cpu", type=device, help="cpu, cuda, cuda:1, ...")
    p.add_argument("--steps", type=positive_int, default=None, help="updates per timed batch (default 10 on CPU, 50 on GPU)")
    p.add_argument("--warmup", type=int, default=3, help="untimed updates first")
    p.add_argument("--compile", choices=["off", "on", "both"], default="off", help="torch.compile the loss")
    p.add_argument("--batch", type=positive_int, default=None, help="sequences per update (default: the preset's)")
    p.add_argument("--length", type=int, default=None, help="sequence length (default: the preset's)")
    p.add_argument("--filter-envs", type=int, nargs="*", default=None,
                   help="env counts for the filter timing (default: 256 on CPU, 4096 on GPU; none to skip)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of the table")
    p.set_defaults(func=run)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _timed_interleaved(fns: list[Callable[[], Any]], calls: int, device: torch.device, rounds: int = 3) -> list[float]:
    """Median seconds per call of each fn over ``rounds`` batches of ``calls``, the fns taking turns in every round
    (so a change of machine load hits them alike)."""
    per: list[list[float]] = [[] for _ in fns]
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            _sync(device)
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            _sync(device)
            per[i].append((time.perf_counter() - t0) / calls)
    return [statistics.median(p) for p in per]


def bench_preset(name: str, device: torch.device, steps: int, warmup: int, compile_modes: list[bool],
                 batch: int | None, length: int | None, filter_envs: list[int]) -> list[dict[str, Any]]:
    """One result per compile mode (timed interleaved); the filter is timed with the eager model."""
    cfg = preset(name)
    B, L = batch or cfg.replay.batch, length or cfg.replay.length
    data = synthetic_sequences(L, B, cfg.prop_dim, cfg.action_dim, cfg.image_shape, cfg.heads.obj_state_dim,
                               cfg.heads.ig_dim, device=device)
    if "image" in data:
        data["image"] = (data["image"] * 255).round().to(torch.uint8)  # as stored by the replay
    trainers, results = [], []
    for c in compile_modes:
        torch.manual_seed(0)
        model = WorldModel(cfg).to(device)
        trainer = WMTrainer(model, compile=c)
        t0 = time.perf_counter()
        trainer.train_step(data)  # the first call compiles (when compiling)
        _sync(device)
        first_s = time.perf_counter() - t0
        for _ in range(warmup):
            trainer.train_step(data)
        trainers.append(trainer)
        results.append({"preset": name, "device": str(device), "compile": c, "batch": B, "length": L,
                        "params": sum(p.numel() for p in model.parameters()), "first_update_s": first_s,
                        "threads": torch.get_num_threads(), "filter": []})
    secs = _timed_interleaved([lambda t=t: t.train_step(data) for t in trainers], steps, device)
    for r, sec in zip(results, secs):
        r.update(update_ms=1e3 * sec, seq_steps_per_s=B * L / sec)
    model = trainers[0].model
    for n in filter_envs:
        step = synthetic_sequences(2, n, cfg.prop_dim, cfg.action_dim, cfg.image_shape, cfg.heads.obj_state_dim,
                                   cfg.heads.ig_dim, device=device)
        filt = WorldModelFilter(model, n)
        img = None if "image" not in step else (step["image"][1] * 255).round().to(torch.uint8)
        args = (step["prop"][1], img, step["prev_action"][1], step["is_first"][1])
        for _ in range(warmup):
            filt.step(*args)
        (fsec,) = _timed_interleaved([lambda: filt.step(*args)], steps, device)
        results[0]["filter"].append({"envs": n, "step_ms": 1e3 * fsec, "env_steps_per_s": n / fsec})
    return results


def run(args: argparse.Namespace) -> int:
    device = torch.device(args.device)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    gpu = device.type == "cuda"
    steps = args.steps or (50 if gpu else 10)
    filter_envs = args.filter_envs if args.filter_envs is not None else ([4096] if gpu else [256])
    modes = {"off": [False], "on": [True], "both": [False, True]}[args.compile]
    results = [r for p in args.presets
               for r in bench_preset(p, device, steps, args.warmup, modes, args.batch, args.length, filter_envs)]
    if args.json:
        emit(json.dumps({"bench": "wm", "torch": torch.__version__, "results": results}, indent=2))
        return 0
    emit(f"world model on {device} (torch {torch.__version__}, {torch.get_num_threads()} threads)")
    emit(f"{'preset':8} {'compile':7} {'params':>10} {'B x L':>7} {'update ms':>10} {'seq-steps/s':>12} {'first s':>8}")
    for r in results:
        emit(f"{r['preset']:8} {str(r['compile']):7} {r['params']:>10,} {r['batch']:>3}x{r['length']:<3} "
              f"{r['update_ms']:>10.1f} {r['seq_steps_per_s']:>12.0f} {r['first_update_s']:>8.1f}")
        for f in r["filter"]:
            emit(f"{'':8} filter {f['envs']} envs: {f['step_ms']:.2f} ms/step, {f['env_steps_per_s']:.0f} env-steps/s")
    return 0
