# SPDX-License-Identifier: MIT
"""``dreamwarp train-wm``: train the world model offline from recorded rollouts (e.g. a teacher's).

    dreamwarp train-wm --rollouts DIR --preset default --out RUN --device cpu --steps 20000 [--resume]

The run directory gets ``config.json`` (the resolved config: the preset with the rollouts' dims), an atomically
written ``checkpoint.pt`` (every --save-every steps and at the end), ``metrics.jsonl`` and, with
--holdout-envs K, ``eval.json`` (object-position error of the last K envs, never trained on). --resume continues
a run exactly (same batches, same result as an uninterrupted run) up to --steps.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path

import torch

from dreamwarp.eval.wm_quality import evaluate_world_model
from dreamwarp.learn.rollout_file import RolloutReader
from dreamwarp.learn.sequence_replay import SequenceReplay
from dreamwarp.learn.wm_checkpoint import (CHECKPOINT_NAME, CONFIG_NAME, atomic_torch_save, rng_state, set_rng_state,
                                           write_config)
from dreamwarp.learn.wm_trainer import WMTrainer
from dreamwarp.models.wm_batch import fields_for
from dreamwarp.models.wm_config import PRESETS, WorldModelConfig, preset
from dreamwarp.models.world_model import WorldModel

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-wm", help="train the world model offline from recorded rollouts",
                       description=__doc__.splitlines()[0])
    p.add_argument("--rollouts", required=True, help="rollout directory (dreamwarp.learn.rollout_file format)")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="world-model preset (default: default)")
    p.add_argument("--out", required=True, help="run directory (config.json, checkpoint.pt, metrics.jsonl)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.add_argument("--steps", type=int, default=10000, help="total gradient steps of the run")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--holdout-envs", type=int, default=0, help="leave the last K envs out of training; evaluate on them")
    p.add_argument("--save-every", type=int, default=1000)
    p.add_argument("--log-every", type=int, default=100)
    p.add_argument("--lr", type=float, default=None, help="override optim.lr")
    p.add_argument("--compile", action="store_true", help="torch.compile the loss")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.set_defaults(func=run)


def resolve_config(name: str, reader: RolloutReader, compile_: bool, lr: float | None) -> WorldModelConfig:
    """The preset with the rollouts' dims (prop, action, image, IG)."""
    cfg = preset(name)
    image = reader.image_shape
    enc = dataclasses.replace(cfg.encoder, use_image=image is not None,
                              **({"image_channels": image[0], "image_size": image[1]} if image is not None else {}))
    if image is not None and image[1] != image[2]:
        raise ValueError(f"{reader.dir}: images must be square, got {image}")
    heads = dataclasses.replace(cfg.heads, ig_dim=int(reader.dims.get("ig", 156)),
                                obj_state_dim=int(reader.dims.get("obj_state", 13)))
    optim = dataclasses.replace(cfg.optim, lr=lr) if lr is not None else cfg.optim
    return dataclasses.replace(cfg, prop_dim=int(reader.dims["prop"]), action_dim=int(reader.dims["action"]),
                               encoder=enc, heads=heads, optim=optim, compile=compile_ or cfg.compile)


def check_compatible(cfg: WorldModelConfig, reader: RolloutReader) -> None:
    """Error if a saved config cannot read these rollouts."""
    want = fields_for(cfg)
    if want != reader.spec:
        diff = {k: (want.get(k), reader.spec.get(k)) for k in set(want) | set(reader.spec) if want.get(k) != reader.spec.get(k)}
        raise ValueError(f"{reader.dir}: rollout fields do not match the run's config (config vs rollouts): {diff}")


def run(args: argparse.Namespace) -> int:
    device = torch.device(args.device)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    reader = RolloutReader(args.rollouts)
    ckpt_path = out / CHECKPOINT_NAME
    if args.resume:
        if not ckpt_path.is_file():
            log.error("%s: nothing to resume (no %s)", out, CHECKPOINT_NAME)
            return 2
        cfg = WorldModelConfig.from_json(out / CONFIG_NAME)
        if args.preset is not None and args.preset != cfg.preset:
            log.error("--preset %s differs from the run's preset %s", args.preset, cfg.preset)
            return 2
        try:
            check_compatible(cfg, reader)
        except ValueError as e:
            log.error("%s", e)
            return 2
    else:
        if ckpt_path.exists():
            log.error("%s already holds a run; pass --resume or choose another --out", out)
            return 2
        cfg = resolve_config(args.preset or "default", reader, args.compile, args.lr)
        out.mkdir(parents=True, exist_ok=True)
        write_config(cfg, out)
        (out / "run.json").write_text(json.dumps(vars(args) | {"func": None}, indent=2, default=str) + "\n")

    N, holdout = reader.num_envs, args.holdout_envs
    if not 0 <= holdout < N:
        log.error("--holdout-envs %d must be in [0, %d) (the rollouts hold %d envs)", holdout, N, N)
        return 2
    if reader.steps < cfg.replay.length:
        log.error("%s: %d steps per env < sequence length %d", reader.dir, reader.steps, cfg.replay.length)
        return 2
    run_info = {"seed": args.seed, "holdout_envs": holdout}  # what decides the batches: must match on resume
    torch.manual_seed(args.seed)
    data = reader.load("cpu", slice(0, N - holdout))
    replay = SequenceReplay.from_sequences(data, fields_for(cfg), device, cfg.replay.image_dtype, seed=args.seed)
    del data
    model = WorldModel(cfg).to(device)
    trainer = WMTrainer(model, compile=cfg.compile or args.compile)
    step = 0
    if args.resume:
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        if ckpt["run"] != run_info:
            log.error("--resume needs the run's --seed and --holdout-envs: saved %s, given %s", ckpt["run"], run_info)
            return 2
        trainer.load_state_dict(ckpt["trainer"])
        replay.generator.set_state(ckpt["replay_generator"])
        set_rng_state(ckpt["rng"], device)
        step = int(ckpt["step"])
        log.info("resumed %s at step %d", out, step)

    def save() -> None:
        atomic_torch_save({"trainer": trainer.state_dict(), "step": step, "replay_generator": replay.generator.get_state(),
                           "rng": rng_state(device), "config": cfg.to_dict(), "run": run_info}, ckpt_path)

    B, L = cfg.replay.batch, cfg.replay.length
    log.info("train-wm: preset %s, %d params, %d train envs x %d steps, batch %d x %d, device %s", cfg.preset,
             sum(p.numel() for p in model.parameters()), N - holdout, reader.steps, B, L, device)
    t0, s0 = time.perf_counter(), step
    with open(out / "metrics.jsonl", "a") as mlog:
        while step < args.steps:
            trainer.train_step(replay.sample(B, L))
            step += 1
            if step % args.log_every == 0 or step == args.steps:
                m = trainer.pop_metrics()
                dt = time.perf_counter() - t0
                m.update(step=step, seq_steps_per_s=(step - s0) * B * L / max(dt, 1e-9))
                mlog.write(json.dumps(m) + "\n")
                mlog.flush()
                log.info("step %d loss %.3f kl %.3f obj_pos_err %.1f cm (%.0f seq-steps/s)", step, m.get("loss", float("nan")),
                         m.get("kl", float("nan")), m.get("obj_pos_err_cm", float("nan")), m["seq_steps_per_s"])
                t0, s0 = time.perf_counter(), step
            if step % args.save_every == 0:
                save()
    save()
    if holdout > 0 and cfg.heads.obj_state:
        held = reader.load("cpu", slice(N - holdout, N))
        q = evaluate_world_model(model, held)
        (out / "eval.json").write_text(json.dumps(q.to_dict() | {"envs": [N - holdout, N], "step": step}, indent=2) + "\n")
        log.info("held-out envs: object position error %.2f cm (constant-prediction baseline %.2f cm)",
                 q.obj_pos_err_cm_mean, q.baseline_obj_pos_err_cm)
    return 0
