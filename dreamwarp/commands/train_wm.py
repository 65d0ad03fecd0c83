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

from dreamwarp.commands._args import (
    check_in_path,
    check_out_dir,
    device,
    nonneg_int,
    positive_float,
    positive_int,
)
from dreamwarp.errors import UserError
from dreamwarp.eval.wm_quality import evaluate_world_model
from dreamwarp.learn.rollout_file import RolloutReader
from dreamwarp.learn.sequence_replay import SequenceReplay
from dreamwarp.learn.wm_checkpoint import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    atomic_torch_save,
    rng_state,
    set_rng_state,
    write_config,
)
from dreamwarp.learn.wm_trainer import WMTrainer
from dreamwarp.models.wm_batch import fields_for
from dreamwarp.models.wm_config import PRESETS, WorldModelConfig, preset
from dreamwarp.models.world_model import WorldModel

log = logging.getLogger(__name__)


def _saved_config(out: Path) -> WorldModelConfig:
    """The run's config.json, with one clear error when it is missing or malformed."""
    path = out / CONFIG_NAME
    try:
        return WorldModelConfig.from_json(path)
    except FileNotFoundError as e:
        raise UserError(f"{path}: missing (the run's config)") from e
    except (ValueError, TypeError, KeyError) as e:
        raise UserError(f"{path}: not a world-model config ({type(e).__name__}: {e})") from e


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-wm", help="train the world model offline from recorded rollouts",
                       description=__doc__.splitlines()[0])
    p.add_argument("--rollouts", required=True, help="rollout directory (dreamwarp.learn.rollout_file format)")
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="world-model preset (default: default)")
    p.add_argument("--out", required=True, help="run directory (config.json, checkpoint.pt, metrics.jsonl)")
    p.add_argument("--device", default="cpu", type=device, help="cpu, cuda, cuda:1, ...")
    p.add_argument("--steps", type=positive_int, default=10000, help="total gradient steps of the run")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--holdout-envs", type=nonneg_int, default=0, help="leave the last K envs out of training; evaluate on them")
    p.add_argument("--save-every", type=positive_int, default=1000)
    p.add_argument("--log-every", type=positive_int, default=100)
    p.add_argument("--lr", type=positive_float, default=None, help="override optim.lr")
    p.add_argument("--compile", action="store_true", help="torch.compile the loss")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's choice)")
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
    out = check_out_dir(args.out)
    check_in_path(args.rollouts, "--rollouts", kind="dir")
    reader = RolloutReader(args.rollouts)
    ckpt_path = out / CHECKPOINT_NAME
    if args.resume:
        if not ckpt_path.is_file():
            raise UserError(f"--resume: {out} holds no {CHECKPOINT_NAME} to resume from")
        cfg = _saved_config(out)
        if args.preset is not None and args.preset != cfg.preset:
            raise UserError(f"--preset {args.preset} differs from the run's preset {cfg.preset}")
        check_compatible(cfg, reader)
    else:
        if ckpt_path.exists() or (out / CONFIG_NAME).exists():
            raise UserError(f"--out {out} already holds a run; pass --resume or choose another --out")
        cfg = resolve_config(args.preset or "default", reader, args.compile, args.lr)
        if not 0 <= args.holdout_envs < reader.num_envs:  # checked before the run folder is made
            raise UserError(f"--holdout-envs {args.holdout_envs} must be in [0, {reader.num_envs}) "
                            f"(the rollouts hold {reader.num_envs} envs)")
        out.mkdir(parents=True, exist_ok=True)
        write_config(cfg, out)
        (out / "run.json").write_text(json.dumps(vars(args) | {"func": None}, indent=2, default=str) + "\n")

    N, holdout = reader.num_envs, args.holdout_envs
    if not 0 <= holdout < N:
        raise UserError(f"--holdout-envs {holdout} must be in [0, {N}) (the rollouts hold {N} envs)")
    if reader.steps < cfg.replay.length:
        raise UserError(f"{reader.dir}: {reader.steps} steps per env < sequence length {cfg.replay.length}")
    run_info = {"seed": args.seed, "holdout_envs": holdout}  # what decides the batches: must match on resume
    torch.manual_seed(args.seed)
    data = reader.load("cpu", slice(0, N - holdout))
    replay = SequenceReplay.from_sequences(data, fields_for(cfg), device, cfg.replay.image_dtype, seed=args.seed)
    del data
    model = WorldModel(cfg).to(device)
    trainer = WMTrainer(model, compile=cfg.compile or args.compile)
    step = 0
    if args.resume:
        try:
            ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        except Exception as e:  # a truncated or foreign file: name it instead of a torch traceback
            raise UserError(f"{ckpt_path}: unreadable checkpoint ({type(e).__name__}: {str(e).strip()[:160]})") from e
        if ckpt["run"] != run_info:
            raise UserError(f"--resume needs the run's --seed and --holdout-envs: saved {ckpt['run']}, given {run_info}")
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
