# SPDX-License-Identifier: MIT
"""Building, training and loading a privileged teacher (PPO on HoiEnv's ``teacher`` group).

A run folder holds ``config.json`` (the resolved :class:`TeacherRunConfig`), ``model_<it>.pt``
checkpoints (atomic) and TensorBoard events. ``train_teacher(cfg)`` resumes from the newest
checkpoint of the folder when ``resume`` is set; ``load_teacher(path)`` rebuilds the policy of a
checkpoint for evaluation or distillation.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dreamwarp.data.clip import HoiClip
from dreamwarp.data.dataset import clips_of_object, load_clips
from dreamwarp.data.segments import SEGMENT_MODES, STILL_MAX_SPEED, STILL_MIN_FRAMES, apply_segments
from dreamwarp.learn.actor_critic import ActorCritic, ActorCriticConfig
from dreamwarp.learn.checkpoint import latest_checkpoint, load_checkpoint
from dreamwarp.learn.distributed import broadcast_module, setup
from dreamwarp.learn.ppo import PPO, PPOConfig
from dreamwarp.learn.runner import OnPolicyRunner, RunnerConfig, seed_everything
from dreamwarp.learn.teacher_presets import get_preset
from dreamwarp.sim.config import SimConfig
from dreamwarp.tasks.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.teacher_observation import teacher_obs_dim
from dreamwarp.tasks.terminations import TerminationConfig

log = logging.getLogger(__name__)


@dataclass
class TeacherRunConfig:
    """Everything a teacher run needs; written as config.json beside the checkpoints."""

    preset: str = "tiny"
    data: str | None = None  # clip file/folder; None = the embedded default clips
    assets: str | None = None
    object_name: str | None = None
    subjects: list[str] | None = None
    device: str = "cpu"
    num_envs: int = 8
    iterations: int = 40
    save_interval: int = 20
    seed: int = 0
    solver: str = "mujoco_warp"
    object_mass_scale: float = 1.0
    compile: bool = False  # torch.compile the env's task terms (same numbers, fewer GPU kernel launches)
    time_limit_s: float | None = None  # stop and save after the iteration that passes this wall time
    action_mode: str = "absolute"  # HoiEnvConfig.action_mode: "absolute" (docs/task.md#actions) or "residual"
    residual_scale: float = 1.0  # HoiEnvConfig.residual_scale
    # "whole": the clips as they are; "still": only their still phases (dreamwarp.data.segments: the root
    # moves < still_max_speed m/s for >= still_min_frames frames), a posture-and-contact curriculum stage
    segments: str = "whole"
    still_max_speed: float = STILL_MAX_SPEED
    still_min_frames: int = STILL_MIN_FRAMES
    ppo: PPOConfig = field(default_factory=PPOConfig)
    network: ActorCriticConfig = field(default_factory=ActorCriticConfig)
    init: ReferenceInitConfig = field(default_factory=ReferenceInitConfig)

    def __post_init__(self) -> None:
        if self.segments not in SEGMENT_MODES:
            raise ValueError(f"segments must be one of {SEGMENT_MODES}, got {self.segments!r}")

    @classmethod
    def from_preset(cls, preset: str, **overrides: Any) -> TeacherRunConfig:
        p = get_preset(preset)
        base = cls(preset=preset, num_envs=p.num_envs, iterations=p.iterations, save_interval=p.save_interval, ppo=p.ppo, network=p.network,
                   compile=p.compile)
        return dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TeacherRunConfig:
        d = dict(d)
        d["ppo"] = PPOConfig(**d.get("ppo", {}))
        net = dict(d.get("network", {}))
        for k in ("actor_hidden", "critic_hidden"):
            if k in net:
                net[k] = tuple(net[k])
        d["network"] = ActorCriticConfig(**net)
        d["init"] = ReferenceInitConfig(**d.get("init", {}))
        return cls(**d)

    def env_config(self, *, num_envs: int | None = None, init: ReferenceInitConfig | None = None,
                   terminations: TerminationConfig | None = None) -> HoiEnvConfig:
        sim = SimConfig(solver=self.solver, object_mass_scale=self.object_mass_scale)
        return HoiEnvConfig(
            num_envs=num_envs or self.num_envs, device=self.device, object_name=self.object_name, sim=sim,
            init=init or self.init, terminations=terminations or TerminationConfig(), seed=self.seed, groups=("teacher",),
            compile=self.compile, action_mode=self.action_mode, residual_scale=self.residual_scale,
        )


def select_clips(cfg: TeacherRunConfig) -> list[HoiClip]:
    """The run's clips: its data, subjects and object (the env's object defaults to the only one), whole
    or cut to their still segments (``cfg.segments``)."""
    clips = load_clips(cfg.data).clips
    if cfg.subjects:
        clips = [c for c in clips if c.subject in cfg.subjects]
    clips = clips_of_object(clips, cfg.object_name, cfg.data or "the embedded clips")[1]
    return apply_segments(clips, cfg.segments, cfg.still_max_speed, cfg.still_min_frames)


def make_env(cfg: TeacherRunConfig, *, num_envs: int | None = None, init: ReferenceInitConfig | None = None,
             terminations: TerminationConfig | None = None, clips: list[HoiClip] | None = None) -> HoiEnv:
    clips = select_clips(cfg) if clips is None else clips
    return HoiEnv(cfg.env_config(num_envs=num_envs, init=init, terminations=terminations), clips, assets_dir=cfg.assets)


def make_policy(cfg: TeacherRunConfig) -> ActorCritic:
    return ActorCritic(teacher_obs_dim(), HoiEnv.num_actions, cfg.network)


def train_teacher(cfg: TeacherRunConfig, out: str | Path, *, resume: bool = False) -> OnPolicyRunner:
    """Train (or continue) a teacher in ``out``; returns the runner (its ``history`` holds the stats)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = latest_checkpoint(out) if resume else None
    if resume:
        saved = out / "config.json"
        if saved.is_file():  # the run's own settings; only the iteration target and device come from the caller
            cfg = dataclasses.replace(TeacherRunConfig.from_dict(json.loads(saved.read_text())),
                                      iterations=cfg.iterations, device=cfg.device, time_limit_s=cfg.time_limit_s)
            log.info("resuming with the saved config of %s", out)
    ctx = setup(cfg.device)  # torchrun: one simulator per rank on cuda:LOCAL_RANK, gradients averaged
    run_cfg = cfg
    if ctx.world_size > 1:
        cfg = dataclasses.replace(cfg, device=ctx.device, seed=cfg.seed + ctx.rank)
    seed_everything(run_cfg.seed)  # identical initial weights on every rank (then broadcast to be sure)
    policy = make_policy(cfg)
    broadcast_module(policy)
    env = make_env(cfg)
    alg = PPO(policy, dataclasses.replace(cfg.ppo, actor_group="teacher"), env.num_envs, env.device)
    runner = OnPolicyRunner(env, alg, RunnerConfig(num_iterations=cfg.iterations, save_interval=cfg.save_interval, seed=cfg.seed,
                                                   progress_bar=ctx.is_main and os.environ.get("CI") is None,
                                                   tensorboard=ctx.is_main, time_limit_s=cfg.time_limit_s),
                            log_dir=out if ctx.is_main else None, run_config=run_cfg)
    if ckpt is not None:
        runner.load(ckpt)
        log.info("resumed from %s at iteration %d", ckpt, runner.iteration)
    runner.learn(cfg.iterations)
    return runner


def load_teacher(path: str | Path, device: str = "cpu") -> tuple[ActorCritic, TeacherRunConfig]:
    """Policy and run config of a checkpoint file (its config.json is read from the same folder)."""
    path = Path(path)
    cfg_file = path.parent / "config.json"
    if not cfg_file.is_file():
        raise FileNotFoundError(f"{cfg_file}: a teacher checkpoint needs the run's config.json beside it")
    cfg = TeacherRunConfig.from_dict(json.loads(cfg_file.read_text()))
    cfg = dataclasses.replace(cfg, device=device)
    policy = make_policy(cfg).to(device)
    state = load_checkpoint(path, map_location=device)
    policy.load_state_dict(state["algorithm"]["policy"])
    policy.eval()
    return policy, cfg


@torch.no_grad()
def rollout_returns(env: HoiEnv, policy: ActorCritic | None, steps: int, *, seed: int = 0) -> dict[str, float]:
    """Mean per-step reward, mean episode length and mean episode return of ``policy`` (deterministic
    mean; None = zero actions) over ``steps`` control steps from a reset; episodes still running count
    with their length and return so far.

    Every call starts from the same states: the env's generator is reseeded with ``seed`` and its
    physical-state buffer (which rollouts update, changing later start states) is restored afterwards,
    so calls with different policies on one env compare them on identical episode starts.
    """
    psi = env.psi.state_dict()
    env.generator.manual_seed(seed)
    total = torch.zeros((), device=env.device)
    lengths, returns, count = (torch.zeros((), device=env.device) for _ in range(3))
    try:
        obs = env.reset()
        for _ in range(steps):
            act = torch.zeros(env.num_envs, env.num_actions, device=env.device) if policy is None else policy.act(obs["teacher"], deterministic=True).mu
            obs, r, term, trunc, info = env.step(act)
            total += r.mean()
            done = term | trunc
            lengths += (info["episode_length"] * done).sum()
            returns += (info["episode_return"] * done).sum()
            count += done.sum()
    finally:
        env.psi.load_state_dict(psi)
    n = count + env.num_envs
    return {"reward_per_step": float(total / steps), "episode_length": float((lengths + env.episode_length.float().sum()) / n),
            "episode_return": float((returns + env.episode_return.sum()) / n)}
