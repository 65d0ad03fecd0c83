# SPDX-License-Identifier: MIT
"""Recording a teacher's rollouts on HoiEnv for offline world-model training (``dreamwarp record-rollouts``).

The env runs with the camera on and the groups teacher (the policy's input), proprio, goal and privileged. Every
record follows :mod:`dreamwarp.models.wm_batch` (Dreamer's arrival order: o_t with the action a_{t-1} and the
reward r_{t-1} that led to it):

=========== =====================================================================================================
prop        concat(proprio [1041], goal [154]) = [1195] (SMPL-X; the world model's default prop_dim, docs/task.md#student-observation)
image       obs["image"] [2, 32, 32] (depth, object mask) in [0, 1], stored as uint8 (x 255)
prev_action the action the env executed (clamped to [-1, 1]) before o_t; 0 where is_first
reward      the env's reward of that step; 0 where is_first
is_first    o_t is an episode's first observation (the reset at the start and every auto-reset)
is_terminal o_t is the kept final observation of a *failed* episode (``terminated``: the MDP ended). A timeout's
            (``truncated``) final observation is kept as well but is not terminal (Dreamer's is_last, implied by
            the next record's is_first)
obj_state   privileged[:, :13]: world object position 3, quat xyzw 4, linear velocity 3, angular velocity 3
ig          privileged[:, 13:-1]: the interaction graph in the heading frame (13:169 for SMPL-X)
obj_contact privileged[:, -1]: object contact flag in {0, 1}
=========== =====================================================================================================

Terminal observations. When an env ends, HoiEnv resets it in place and returns the new episode's first
observation; the ended episode's last one is in ``info["final_obs"]``. As in the online replay
(:class:`dreamwarp.learn.world_model.replay.SequenceReplay`, ``add(terminal, mask=done)`` before the regular add),
that env then has two records for the step: the final observation, then the first one. So column n of the file is
env n's own sequence of records, and after a reset it runs one record ahead of the control step count (columns are
not aligned in time with each other; the world model never relates columns). Each env's records go through a
device ring of ``chunk_steps + 1 + max_backlog`` slots; the file gets one row per control step, and at most
``max_backlog`` extra (terminal) records per env are pending: beyond that (envs that fail every step or two) a
terminal record is skipped and counted (header ``meta.dropped_terminal_records``). A terminal observation with
non-finite values (a ``nonfinite`` failure) is skipped and counted the same way.

The env is the teacher's robot (``TeacherRunConfig.robot``): a G1 teacher's recording holds the G1's sizes (prop,
action, IG), which ``train-wm`` reads from its header.

The loop syncs with the host only once per chunk (the copy to the writer) and at the end (summary statistics).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from dreamwarp.data.clip import ClipError
from dreamwarp.env.hoi_env import HoiEnv
from dreamwarp.learn.rollouts.file import RolloutFormatError, RolloutWriter
from dreamwarp.learn.runners.teacher import (
    TeacherRunConfig,
    load_teacher,
    run_robot,
    select_clips,
)
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig
from dreamwarp.models.wm_batch import FIELD_ORDER
from dreamwarp.tasks.terminations import TerminationConfig

log = logging.getLogger(__name__)

GROUPS = ("teacher", "proprio", "goal", "privileged")
OBJ_STATE_DIM = 13  # G.2: world object pos 3, quat 4, lin vel 3, ang vel 3
DEFAULT_NOISE = math.exp(ActorCriticConfig().init_log_std)  # D.7: the teacher's fixed sigma exp(-2.9) ~ 0.055
IMAGE_TOLERANCE = 1e-4  # ours: the camera's resize can exceed 1 by float rounding (1 + 1e-7); beyond this is an error


def wm_records(obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Observation groups [N, ...] -> the observation part of a record: prop, image (float), obj_state, ig,
    obj_contact (see the module docstring)."""
    for g in ("proprio", "goal", "privileged", "image"):
        if g not in obs:
            raise KeyError(f"wm_records: the env's observation lacks group {g!r} (needs camera=True and groups {GROUPS})")
    priv = obs["privileged"]
    ig = priv.shape[-1] - OBJ_STATE_DIM - 1  # the robot's IG: 3 per body (156 for SMPL-X, 177 for the G1)
    if ig < 3 or ig % 3:
        raise ValueError(f"wm_records: privileged group has width {priv.shape[-1]}, expected object state "
                         f"{OBJ_STATE_DIM} + IG 3 x bodies + contact 1 (170 for SMPL-X)")
    return {
        "prop": torch.cat([obs["proprio"], obs["goal"]], dim=-1),
        "image": obs["image"],
        "obj_state": priv[:, :OBJ_STATE_DIM],
        "ig": priv[:, OBJ_STATE_DIM:-1],
        "obj_contact": priv[:, -1],
    }


def quantize_image(x: torch.Tensor) -> torch.Tensor:
    """Float image in [0, 1] -> uint8 (x 255, rounded), as the rollout writer and the replay store it."""
    return (x.float() * 255.0).round().clamp(0, 255).to(torch.uint8)


class RolloutRecorder:
    """Steps ``env`` with ``policy`` and writes every record to ``writer`` (see the module docstring).

    Args:
        env: a HoiEnv built with camera=True and the groups of :data:`GROUPS`.
        writer: an open RolloutWriter of the env's dims (``RolloutRecorder.dims(obs)``).
        policy: the teacher (deterministic mean ``policy.mu(obs["teacher"])``), or None for zero actions.
        action_noise: std of the Gaussian noise added to the actions (0 = none).
        max_backlog: extra (terminal) records an env may hold ahead of the row count (see the module docstring).
        seed: seed of the noise generator.

    ``start()`` resets the env (or takes the observation of a reset just done) and stages the first records;
    ``step()`` runs one control step (returns what ``env.step`` returned); ``finish()`` writes the rows still
    staged and returns summary statistics. The file gets one row per control step plus the reset's.
    """

    def __init__(self, env: HoiEnv, writer: RolloutWriter, policy: ActorCritic | None = None, action_noise: float = 0.0,
                 max_backlog: int | None = None, seed: int = 0) -> None:
        if action_noise < 0 or not math.isfinite(action_noise):
            raise ValueError(f"RolloutRecorder: action_noise must be a finite value >= 0, got {action_noise}")
        if writer.num_envs != env.num_envs:
            raise ValueError(f"RolloutRecorder: writer has {writer.num_envs} envs, env has {env.num_envs}")
        self.env, self.writer, self.policy, self.action_noise = env, writer, policy, float(action_noise)
        self.device = env.device
        n, self.chunk = env.num_envs, writer.chunk_steps
        self.max_backlog = self.chunk if max_backlog is None else int(max_backlog)
        if self.max_backlog < 0:
            raise ValueError(f"RolloutRecorder: max_backlog must be >= 0, got {max_backlog}")
        self.capacity = self.chunk + 1 + self.max_backlog  # ring slots per env (bound derived in _push)
        self.ring = {name: torch.zeros((n, self.capacity, *fs.shape), device=self.device,
                                       dtype=torch.bool if fs.kind == "bool" else torch.uint8 if fs.kind == "image" else torch.float32)
                     for name, fs in writer.spec.items()}
        self.written = torch.zeros(n, dtype=torch.long, device=self.device)  # records staged per env (all time)
        self.rows_out = 0  # rows handed to the writer (host)
        self.regular = 0  # regular records per env so far = control steps + 1 (host)
        self._rows = torch.arange(n, device=self.device)
        self._generator = torch.Generator(device=self.device).manual_seed(seed)
        z = lambda: torch.zeros((), device=self.device)
        self.stats = {"episodes": z(), "failures": z(), "timeouts": z(), "dropped_terminal_records": z(),
                      "reward_sum": z(), "bad_image": torch.zeros((), dtype=torch.bool, device=self.device)}
        self.obs: dict[str, torch.Tensor] | None = None

    @staticmethod
    def dims(obs: dict[str, torch.Tensor]) -> dict[str, Any]:
        """RolloutWriter dims of an observation: prop_dim, image_shape, ig_dim."""
        r = wm_records(obs)
        return {"prop_dim": r["prop"].shape[-1], "image_shape": tuple(r["image"].shape[1:]), "ig_dim": r["ig"].shape[-1],
                "obj_state_dim": OBJ_STATE_DIM}

    # ------------------------------------------------------------------------------------------ staging
    def _push(self, obs: dict[str, torch.Tensor], prev_action: torch.Tensor, reward: torch.Tensor,
              is_first: torch.Tensor, is_terminal: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Stage one record per env (only where ``mask``) at each env's ring slot; no host sync.

        Bound: regular records pending <= chunk + 1 (a chunk of rows leaves once one more row is staged, so that
        ``finish`` always has the last rows to write) and extra records <= max_backlog (the caller's mask), so an
        env never holds more than ``capacity`` unwritten records."""
        rec = wm_records(obs)
        img = rec["image"]
        bad = ~torch.isfinite(img) | (img < -IMAGE_TOLERANCE) | (img > 1.0 + IMAGE_TOLERANCE)
        bad = bad.flatten(1).any(1)
        self.stats["bad_image"] |= (bad if mask is None else bad & mask).any()
        rec.update(image=quantize_image(img), prev_action=prev_action, reward=reward, is_first=is_first, is_terminal=is_terminal)
        slot = self.written % self.capacity
        for name, buf in self.ring.items():
            value = rec[name].to(buf.dtype)
            if mask is not None:
                value = torch.where(mask.view(-1, *([1] * (value.dim() - 1))), value, buf[self._rows, slot])
            buf[self._rows, slot] = value
        self.written = self.written + (1 if mask is None else mask.long())

    def _emit(self, rows: int) -> None:
        """Hand the next ``rows`` rows (complete for every env) to the writer: one device->host copy."""
        if rows <= 0:
            return
        if bool(self.stats["bad_image"]):
            raise RolloutFormatError(f"RolloutRecorder ({self.writer.dir}): the env's image values leave [0, 1] "
                                     f"(beyond {IMAGE_TOLERANCE}) or are not finite")
        idx = (self.rows_out + torch.arange(rows, device=self.device)) % self.capacity
        block = {name: buf[:, idx].transpose(0, 1).cpu() for name, buf in self.ring.items()}  # [rows, N, ...]
        for t in range(rows):
            self.writer.append(**{k: block[k][t] for k in FIELD_ORDER if k in block})
        self.rows_out += rows

    def _act(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        n, a = self.env.num_envs, self.env.num_actions
        if self.policy is None:
            act = torch.zeros(n, a, device=self.device)
        else:
            act = self.policy.mu(obs["teacher"])
        if self.action_noise > 0:
            act = act + self.action_noise * torch.randn(act.shape, generator=self._generator, device=self.device)
        return act.clamp(-1.0, 1.0)  # what HoiEnv executes

    # ------------------------------------------------------------------------------------------ the loop
    @torch.no_grad()
    def start(self, obs: dict[str, torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
        """Reset the env (unless ``obs``, the observation of a reset just done, is given) and stage its first
        observation (is_first everywhere)."""
        obs = self.env.reset() if obs is None else obs
        n, a = self.env.num_envs, self.env.num_actions
        ones = torch.ones(n, dtype=torch.bool, device=self.device)
        self._push(obs, torch.zeros(n, a, device=self.device), torch.zeros(n, device=self.device), ones, ~ones)
        self.obs, self.regular = obs, 1
        self._maybe_emit()
        return obs

    @torch.no_grad()
    def step(self) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """One control step: act, env.step, stage the final observations of ended envs, then the returned ones."""
        if self.obs is None:
            raise RuntimeError("RolloutRecorder: call start() before step()")
        action = self._act(self.obs)
        obs, reward, terminated, truncated, info = self.env.step(action)
        done = terminated | truncated
        final = info["final_obs"]
        finite = torch.ones_like(done)
        for k, v in wm_records(final).items():
            finite &= torch.isfinite(v.float()).flatten(1).all(1) if v.dim() > 1 else torch.isfinite(v.float())
        room = (self.written - self.regular) < self.max_backlog
        keep = done & finite & room
        self._push(final, action, reward, torch.zeros_like(done), terminated & keep, mask=keep)
        zeros_a = torch.zeros_like(action)
        self._push(obs, torch.where(done[:, None], zeros_a, action), torch.where(done, torch.zeros_like(reward), reward),
                   done, torch.zeros_like(done))
        s = self.stats
        s["episodes"] += done.sum()
        s["failures"] += terminated.sum()
        s["timeouts"] += (truncated & ~terminated).sum()
        s["dropped_terminal_records"] += (done & ~keep).sum()
        s["reward_sum"] += reward.sum()
        self.obs = obs
        self.regular += 1
        self._maybe_emit()
        return obs, reward, terminated, truncated, info

    def _maybe_emit(self) -> None:
        if self.regular - self.rows_out > self.chunk:
            self._emit(self.chunk)

    def finish(self) -> dict[str, Any]:
        """Write the staged rows (one per control step plus the reset's) and flush the writer; returns the
        summary, which is also stored in the header's meta."""
        if self.obs is None:
            raise RuntimeError("RolloutRecorder: call start() before finish()")
        s = {k: float(v) for k, v in self.stats.items() if k != "bad_image"}
        steps = max(self.regular - 1, 1)
        summary = {"control_steps": self.regular - 1, "rows": self.regular, "episodes_ended": int(s["episodes"]),
                   "failures": int(s["failures"]), "timeouts": int(s["timeouts"]),
                   "dropped_terminal_records": int(s["dropped_terminal_records"]),
                   "reward_per_step": s["reward_sum"] / (steps * self.env.num_envs)}
        self.writer.meta.update(summary)  # before the last rows, so that the header written with them holds it
        self._emit(self.regular - self.rows_out)
        self.writer.flush()
        return summary


def recording_run_config(checkpoint: str | Path | None, *, num_envs: int, device: str, data: str | None = None,
                         object_name: str | None = None, seed: int = 0,
                         assets: str | None = None) -> tuple[ActorCritic | None, TeacherRunConfig]:
    """The teacher (or None) and the run config the env is built from: the teacher's own, with the recording's
    envs, device, seed and (optionally) other clips of the same object."""
    if checkpoint is None:
        cfg = TeacherRunConfig(data=data, assets=assets, object_name=object_name, device=device, num_envs=num_envs, seed=seed)
        return None, cfg
    policy, cfg = load_teacher(checkpoint, device)
    if object_name is not None and cfg.object_name is not None and object_name != cfg.object_name:
        raise ClipError(f"{checkpoint}: the teacher was trained on object {cfg.object_name!r}, not {object_name!r}")
    cfg = dataclasses.replace(cfg, data=data if data is not None else cfg.data, assets=assets if assets is not None else cfg.assets,
                              object_name=object_name or cfg.object_name, device=device, num_envs=num_envs, seed=seed,
                              compile=False)  # a recording is too short to repay torch.compile
    return policy, cfg


def make_recording_env(cfg: TeacherRunConfig, terminations: TerminationConfig | None = None) -> HoiEnv:
    """HoiEnv of the run config (its robot) with the camera on and the groups teacher, proprio, goal, privileged."""
    env_cfg = dataclasses.replace(cfg.env_config(terminations=terminations), camera=True, groups=GROUPS)
    if terminations is not None:  # the start-frame window follows the episode cap (ReferenceInitConfig.rollout_length)
        env_cfg = dataclasses.replace(env_cfg, init=dataclasses.replace(env_cfg.init, rollout_length=terminations.rollout_length))
    return HoiEnv(env_cfg, select_clips(cfg), assets_dir=cfg.assets, robot=run_robot(cfg))


def record_teacher_rollouts(checkpoint: str | Path | None, out_dir: str | Path, *, steps: int, num_envs: int,
                            device: str = "cpu", data: str | None = None, object_name: str | None = None, seed: int = 0,
                            action_noise: float | None = None, assets: str | None = None,
                            terminations: TerminationConfig | None = None, chunk_steps: int = 64,
                            max_backlog: int | None = None, overwrite: bool = False,
                            progress: bool = True) -> dict[str, Any]:
    """Record ``steps`` rows per env (row 0 = the reset, then one per control step) of the teacher in
    ``checkpoint`` (None: zero actions) on ``num_envs`` envs into ``out_dir`` (rollout_file format).

    ``action_noise``: std of Gaussian noise on the actions (None = the teacher's fixed sigma, ~0.055, D.7).
    ``terminations``: episode-end settings (default: InterMimic's, episodes of up to 300 steps). ``progress``: a
    tqdm bar "rollouts" over the ``steps - 1`` control steps with its ETA (the bar of the other stages, on stderr).
    Returns the summary written to the header's meta.
    """
    if steps < 1:
        raise ValueError(f"record_teacher_rollouts: steps must be >= 1, got {steps}")
    if (Path(out_dir) / "header.json").exists() and not overwrite:  # before the (slow) env build
        raise RolloutFormatError(f"{out_dir}: already holds a rollout (header.json): replace it with --overwrite, "
                                 "or choose another --out")
    noise = DEFAULT_NOISE if action_noise is None else float(action_noise)
    policy, cfg = recording_run_config(checkpoint, num_envs=num_envs, device=device, data=data, object_name=object_name,
                                       seed=seed, assets=assets)
    torch.manual_seed(seed)
    env = make_recording_env(cfg, terminations)
    meta = {"source": "dreamwarp.learn.rollouts.record", "checkpoint": str(checkpoint) if checkpoint is not None else None,
            "policy": "teacher mean" if policy is not None else "zero actions", "action_noise": noise,
            "object": env.object_name, "clips": list(env.motion.names),
            "data": cfg.data, "seed": seed, "episode_cap": (terminations or TerminationConfig()).rollout_length}
    obs = env.reset()
    if policy is not None and policy.obs_dim != obs["teacher"].shape[-1]:
        raise ValueError(f"{checkpoint}: the teacher reads {policy.obs_dim} values, the env's teacher group has "
                         f"{obs['teacher'].shape[-1]}")
    dims = RolloutRecorder.dims(obs)
    writer = RolloutWriter(out_dir, num_envs, dims["prop_dim"], env.num_actions, dims["image_shape"],
                           obj_state_dim=dims["obj_state_dim"], ig_dim=dims["ig_dim"], chunk_steps=chunk_steps,
                           image_dtype="uint8", meta=meta, overwrite=overwrite)
    rec = RolloutRecorder(env, writer, policy, noise, max_backlog, seed)
    rec.start(obs)
    with tqdm(total=steps - 1, unit="step", desc="rollouts", disable=not progress, dynamic_ncols=True) as bar:
        for _ in range(steps - 1):
            rec.step()
            bar.update(1)
    summary = rec.finish()
    log.info("recorded %d rows x %d envs into %s (%d episodes ended: %d failures, %d timeouts; %d terminal records "
             "skipped; reward/step %.3f)", steps, num_envs, out_dir, summary["episodes_ended"], summary["failures"],
             summary["timeouts"], summary["dropped_terminal_records"], summary["reward_per_step"])
    return summary

