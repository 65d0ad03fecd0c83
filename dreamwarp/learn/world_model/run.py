# SPDX-License-Identifier: MIT
"""Offline world-model runs (``dreamwarp train-wm``) as a library function, and loading their models.

    result = train_world_model(WorldModelRunConfig(rollouts="roll", preset="tiny", steps=2000), "runs/wm")
    model, ckpt = load_world_model("runs/wm", device="cuda")

A run folder holds ``config.json`` (the resolved :class:`~dreamwarp.models.wm_config.WorldModelConfig`: the
preset with the rollouts' dims), ``run.json`` (the :class:`WorldModelRunConfig` it was started with),
``checkpoint.pt`` (every ``save_every`` steps and at the end; written and read by
:mod:`dreamwarp.learn.runners.checkpoint`: temp file, fsync, rename, CRC-checked on reading), ``metrics.jsonl`` and
TensorBoard events (:class:`~dreamwarp.learn.runners.metrics_sink.MetricsSink`) and, with ``holdout_envs`` K,
``eval.json`` (object-position error on the last K envs, never trained on). A folder that already holds a run
is refused unless ``resume`` (continue exactly: same batches, same result as an uninterrupted run, up to
``steps``) or ``overwrite`` (move it aside to ``<out>.old-<UTC time>``).

Under ``torchrun --nproc-per-node K`` (``train/world_model.py``) every rank trains the same model on its own
contiguous share of the training envs with its own replay sampling (seed + rank) on ``cuda:LOCAL_RANK``;
:class:`WMTrainer` averages the gradients and pools the head-target statistics over ranks, so all ranks keep one
model. ``replay.batch`` is per rank (K x batch sequences per step). Rank 0 writes the folder, the metrics (loss terms
averaged over ranks; ``seq_steps_per_s`` of all ranks together) and the checkpoint, which also holds every rank's
replay generator and RNG state so that a resume with the same K continues exactly; an error on one rank stops every
rank with it (:func:`dreamwarp.distributed.stop_together`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from dreamwarp.config_io import config_to_dict, load_config_json
from dreamwarp.distributed import (
    DistContext,
    all_reduce_mean,
    barrier,
    broadcast_module,
    is_distributed,
    setup,
    stop_together,
)
from dreamwarp.errors import UserError
from dreamwarp.learn.rollouts.file import RolloutReader
from dreamwarp.learn.runners.checkpoint import (
    CONFIG_NAME,
    WM_CHECKPOINT,
    load_checkpoint,
    prepare_run_folder,
    require_keys,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from dreamwarp.learn.runners.metrics_sink import MetricsSink
from dreamwarp.learn.runners.run_settings import check_resume_target, weights_of
from dreamwarp.learn.runners.stop_signals import StopSignals
from dreamwarp.learn.world_model.replay import SequenceReplay
from dreamwarp.learn.world_model.trainer import WMTrainer
from dreamwarp.models.wm_batch import fields_for
from dreamwarp.models.wm_config import WorldModelConfig, preset
from dreamwarp.models.world_model import WorldModel

log = logging.getLogger(__name__)

CHECKPOINT_NAME = WM_CHECKPOINT
RUN_NAME = "run.json"
CHECKPOINT_KEYS = ("trainer", "step", "replay_generator", "rng", "run")  # what a world-model checkpoint holds
DEFAULT_PRESET = "default"


@dataclass(frozen=True)
class WorldModelRunConfig:
    """One offline world-model run: its data, preset and loop settings (the model's own are WorldModelConfig)."""

    rollouts: str  # rollout directory (dreamwarp.learn.rollouts.file format)
    preset: str | None = None  # world-model preset (default: default; on --resume: the run's own)
    device: str = "cpu"  # cpu, cuda, cuda:1, ...
    steps: int = 10000  # total gradient steps of the run
    seed: int = 0  # seeds the model's initial weights and the replay's sampling; a resume must keep it
    holdout_envs: int = 0  # leave the last K envs out of training; evaluate on them
    save_every: int = 1000  # save checkpoint.pt every K steps (and at the end)
    log_every: int = 100  # one metrics.jsonl line (and TensorBoard scalars) every K steps
    lr: float | None = None  # override optim.lr
    compile: bool = False  # torch.compile the loss


@dataclass
class WorldModelRunResult:
    """What :func:`train_world_model` leaves: the trained model, its step count, the held-out quality."""

    model: WorldModel
    config: WorldModelConfig
    step: int
    eval: dict[str, Any] | None  # eval.json's content (holdout_envs > 0 and an object-state head), else None
    interrupted: str | None = None  # the signal (SIGINT / SIGTERM) that stopped the run after saving, if one did
    checkpoint: Path | None = None  # the checkpoint the run saved last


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


def saved_config(run: str | Path) -> WorldModelConfig:
    """The run's config.json, with one clear error naming it when it is missing or does not fit (a
    :class:`~dreamwarp.config_io.ConfigError` naming the file and the key)."""
    path = Path(run) / CONFIG_NAME
    try:
        return load_config_json(WorldModelConfig, path)
    except FileNotFoundError as e:
        raise UserError(f"{path}: missing (the run's config)") from e


def train_world_model(cfg: WorldModelRunConfig, out: str | Path, *, resume: bool = False,
                      overwrite: bool = False) -> WorldModelRunResult:
    """Train (or with ``resume`` continue) the world model of ``cfg`` in ``out`` up to ``cfg.steps`` steps.

    Bad input (an existing run without ``resume`` / ``overwrite``, a resume with another preset, seed,
    hold-out or incompatible rollouts, a corrupt checkpoint) raises an error naming the file or setting before
    anything is written. Under torchrun: data-parallel over the ranks (see the module docstring)."""
    ctx = setup(cfg.device)
    with stop_together():
        return _train(cfg, Path(out), ctx, resume, overwrite)


def env_share(num_envs: int, ctx: DistContext) -> slice:
    """Rank ``ctx.rank``'s contiguous share of ``num_envs`` training envs (sizes differ by at most one)."""
    if num_envs < ctx.world_size:
        raise UserError(f"{num_envs} training envs for {ctx.world_size} ranks: each rank needs at least one")
    lo = ctx.rank * num_envs // ctx.world_size
    return slice(lo, (ctx.rank + 1) * num_envs // ctx.world_size)


def _gather(obj: Any, ctx: DistContext) -> list[Any]:
    """Every rank's ``obj`` (a one-element list for one process)."""
    if not is_distributed():
        return [obj]
    out: list[Any] = [None] * ctx.world_size
    torch.distributed.all_gather_object(out, obj)
    return out


def _train(cfg: WorldModelRunConfig, out: Path, ctx: DistContext, resume: bool, overwrite: bool) -> WorldModelRunResult:
    device = torch.device(ctx.device)
    prepare_run_folder(out, resume=resume, overwrite=overwrite, write=False, checkpoint_name=CHECKPOINT_NAME)
    reader = RolloutReader(cfg.rollouts)
    ckpt_path = out / CHECKPOINT_NAME
    if resume:
        wm_cfg = saved_config(out)
        if cfg.preset is not None and cfg.preset != wm_cfg.preset:
            raise UserError(f"--preset {cfg.preset} differs from the run's preset {wm_cfg.preset}")
        check_compatible(wm_cfg, reader)
    else:
        wm_cfg = resolve_config(cfg.preset or DEFAULT_PRESET, reader, cfg.compile, cfg.lr)
    N, holdout = reader.num_envs, cfg.holdout_envs
    if not 0 <= holdout < N:  # checked before the run folder is made
        raise UserError(f"--holdout-envs {holdout} must be in [0, {N}) (the rollouts hold {N} envs)")
    if reader.steps < wm_cfg.replay.length:
        raise UserError(f"{reader.dir}: {reader.steps} steps per env < sequence length {wm_cfg.replay.length}")
    run_info: dict[str, Any] = {"seed": cfg.seed, "holdout_envs": holdout}  # what decides the batches: must match on resume
    if ctx.world_size > 1:
        run_info["world_size"] = ctx.world_size  # each rank's share of the envs and its replay stream
    ckpt = None
    if resume:
        ckpt = load_checkpoint(ckpt_path, "cpu", allow_unversioned=True)  # CRC-checked: a corrupt file is named
        require_keys(ckpt, ckpt_path, *CHECKPOINT_KEYS)
        if ckpt["run"] != run_info:
            raise UserError(f"--resume needs the run's --seed, --holdout-envs and number of torchrun processes: saved "
                            f"{ckpt['run']}, given {run_info}")
        check_resume_target(ckpt["step"], cfg.steps, out, "--steps")
    share = env_share(N - holdout, ctx)
    data = reader.load("cpu", share)  # every chunk read and checked (a truncated one named) before anything is written
    barrier()  # torchrun: every rank checked the folder and its inputs (above) before rank 0 writes into it
    if ctx.is_main:
        prepare_run_folder(out, resume=resume, overwrite=overwrite, checkpoint_name=CHECKPOINT_NAME)
        if not resume:
            wm_cfg.to_json(out / CONFIG_NAME)
            (out / RUN_NAME).write_text(json.dumps(config_to_dict(cfg) | {"out": str(out), "world_size": ctx.world_size},
                                                   indent=2) + "\n")
    barrier()  # the folder is ready before any rank goes on

    torch.manual_seed(cfg.seed)
    replay = SequenceReplay.from_sequences(data, fields_for(wm_cfg), device, wm_cfg.replay.image_dtype,
                                           seed=cfg.seed + ctx.rank)
    del data
    model = WorldModel(wm_cfg).to(device)
    broadcast_module(model)  # one model on every rank (the same seed made it; torchrun: to be sure)
    trainer = WMTrainer(model, compile=wm_cfg.compile or cfg.compile)
    step = 0
    if ckpt is not None:
        with weights_of(ckpt_path, f"does not fit the model of {out / CONFIG_NAME}", (KeyError, RuntimeError, ValueError)):
            trainer.load_state_dict(ckpt["trainer"])
        gens, rngs = ckpt.get("replay_generators"), ckpt.get("rngs")
        replay.generator.set_state(gens[ctx.rank] if gens is not None else ckpt["replay_generator"])
        set_rng_state(rngs[ctx.rank] if rngs is not None else ckpt["rng"], device)
        step = int(ckpt["step"])
        log.info("resumed %s at step %d", out, step)

    def save() -> None:  # every rank calls it (the gathers); rank 0 writes
        gens, rngs = _gather(replay.generator.get_state(), ctx), _gather(rng_state(), ctx)
        if ctx.is_main:
            state = {"trainer": trainer.state_dict(), "step": step, "replay_generator": gens[0], "rng": rngs[0],
                     "config": wm_cfg.to_dict(), "run": run_info}
            if ctx.world_size > 1:
                state |= {"replay_generators": gens, "rngs": rngs}
            save_checkpoint(ckpt_path, state)

    B, L = wm_cfg.replay.batch, wm_cfg.replay.length
    if ctx.is_main:
        log.info("train-wm: preset %s, %d params, %d train envs x %d steps, batch %d x %d, device %s, %d rank(s)",
                 wm_cfg.preset, sum(p.numel() for p in model.parameters()), N - holdout, reader.steps, B, L, device,
                 ctx.world_size)
    t0, s0 = time.perf_counter(), step
    stop, interrupted = StopSignals(), None
    with MetricsSink(out, step_key="step") if ctx.is_main else contextlib.nullcontext() as sink, stop:
        if sink is not None and ckpt is not None:
            sink.drop_after(step)  # lines logged after the checkpoint (a kill between a log and a save)
        while step < cfg.steps:
            trainer.train_step(replay.sample(B, L))
            step += 1
            # a stop signal: every rank stops at the same step (torchrun: checked at the log steps), then saves
            if (not is_distributed() or step % cfg.log_every == 0) and stop.received(device) and step < cfg.steps:
                interrupted = stop.name
                log.warning("%s: stopped after step %d; saving %s", interrupted, step, ckpt_path)
                break
            if step % cfg.log_every == 0 or step == cfg.steps:
                m = all_reduce_mean(trainer.pop_metrics(), device)  # the same keys on every rank (skips are global)
                dt = time.perf_counter() - t0
                m["seq_steps_per_s"] = (step - s0) * B * L * ctx.world_size / max(dt, 1e-9)
                t0, s0 = time.perf_counter(), step
                if sink is not None:
                    sink.log(step, m)
                    log.info("step %d loss %.3f kl %.3f obj_pos_err %.1f cm (%.0f seq-steps/s)", step,
                             m.get("loss", float("nan")), m.get("kl", float("nan")), m.get("obj_pos_err_cm", float("nan")),
                             m["seq_steps_per_s"])
            if step % cfg.save_every == 0:
                save()
    save()
    result = WorldModelRunResult(model=model, config=wm_cfg, step=step, eval=None, interrupted=interrupted,
                                 checkpoint=ckpt_path)
    if interrupted is None and holdout > 0 and wm_cfg.heads.obj_state and ctx.is_main:
        from dreamwarp.learn.world_model.quality import evaluate_world_model

        q = evaluate_world_model(model, reader.load("cpu", slice(N - holdout, N)))
        result.eval = q.to_dict() | {"envs": [N - holdout, N], "step": step}
        (out / "eval.json").write_text(json.dumps(result.eval, indent=2) + "\n")
        log.info("held-out envs: object position error %.2f cm (constant-prediction baseline %.2f cm)",
                 q.obj_pos_err_cm_mean, q.baseline_obj_pos_err_cm)
    return result


def resolve_run_dir(path: str | Path) -> Path:
    """A run directory, or a checkpoint file inside one -> the run directory (with a clear error if neither)."""
    p = Path(path)
    if p.is_file():
        p = p.parent
    if not (p / CONFIG_NAME).is_file() or not (p / CHECKPOINT_NAME).is_file():
        raise FileNotFoundError(f"{path}: not a world-model run directory (needs {CONFIG_NAME} and {CHECKPOINT_NAME})")
    return p


def load_world_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[WorldModel, dict[str, Any]]:
    """The trained model of a run directory (or its checkpoint file) on ``device``, and the checkpoint dict.

    The checkpoint is CRC-checked before it is read (:class:`~dreamwarp.learn.runners.checkpoint.CheckpointError` naming
    it when truncated or corrupt); config.json is read strictly (an error naming the file and key)."""
    run = resolve_run_dir(path)
    cfg = saved_config(run)
    ckpt_path = run / CHECKPOINT_NAME
    ckpt = load_checkpoint(ckpt_path, "cpu", allow_unversioned=True)
    require_keys(ckpt, ckpt_path, "trainer", "step")
    model = WorldModel(cfg)
    with weights_of(ckpt_path, f"its model does not fit {run / CONFIG_NAME}"):
        model.load_state_dict(ckpt["trainer"]["model"])
    return model.to(device), ckpt
