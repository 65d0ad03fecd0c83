# SPDX-License-Identifier: MIT
"""The single-stage Dreamer baseline's run (``dreamwarp train-dreamer``; docs/student.md#dreamer-baseline, DreamMimic Tables I/II).

The RSSM world model and a DreamerV3 actor-critic trained in imagination on the task reward
(:class:`~dreamwarp.learn.algorithms.dreamer.Dreamer`), collecting experience in HoiEnv with the camera on and only
the ``proprio``, ``goal`` and ``image`` groups: the student's inputs, the teacher's reward and terminations, no
teacher. A run folder is laid out as a teacher's or a student's (``config.json``, ``model_<it>.pt``, ``metrics.jsonl``,
TensorBoard events) on the same :class:`OnPolicyRunner` (an iteration = ``algorithm.horizon`` env steps, then the
gradient steps due), with the same folder rules, resume checks, signals and time-based saves; ``dreamwarp eval``
takes its checkpoints (:class:`~dreamwarp.eval.policy_adapter.DreamerAdapter`).

The world model is ``wm_preset`` fitted to the env (as a new student world model) with only its reward head (the
privileged, contact and object-state heads need privileged targets) plus the algorithm's continuation head. Replay
settings (capacity, batch x length, train_ratio, warm-up) are ``replay``, copied into ``wm_config.replay``.

Presets: ``tiny`` (CPU tests: 2 envs x 16 steps an iteration, one gradient step of 4 x 8 each, small networks) and
``gpu-1k`` (1024 envs, the DreamMimic world model (G.1) as the student's, v1's batch 16 x 64; train_ratio 1 = 16
gradient steps per iteration of 16 x 1024 env-steps, ours: v1's dmc ratio 512 would be 8,192 per iteration).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dreamwarp.data.clip import HoiClip
from dreamwarp.data.segments import SEGMENT_MODES, STILL_MAX_SPEED, STILL_MIN_FRAMES
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.errors import UserError
from dreamwarp.learn.algorithms.dreamer import Dreamer, DreamerConfig
from dreamwarp.learn.runners.checkpoint import CheckpointError, prepare_run_folder
from dreamwarp.learn.runners.on_policy import OnPolicyRunner, seed_everything
from dreamwarp.learn.runners.run_settings import (  # noqa: F401 - PATH_FIELDS, RESUMABLE re-exported (train-dreamer)
    PATH_FIELDS,
    RESUMABLE,
    RUN_FLAGS,
    config_beside,
    load_run_checkpoint,
    resume_run,
    runner_config,
    weights_of,
)
from dreamwarp.learn.runners.teacher import TeacherRunConfig, saved_config
from dreamwarp.learn.runners.teacher import select_clips as teacher_clips
from dreamwarp.models.dreamer_actor_critic import DreamerNetConfig, GaussianActor
from dreamwarp.models.wm_config import ReplayConfig, WorldModelConfig
from dreamwarp.models.world_model import WorldModel
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig

log = logging.getLogger(__name__)

# command-line flag of a config field, where it is not "--" + the field name with dashes (the shared fields' from
# run_settings.RUN_FLAGS; RESUMABLE and PATH_FIELDS are run_settings', the same for every run type)
FLAGS = {**RUN_FLAGS, "replay.train_ratio": "--train-ratio"}
GROUPS = ("proprio", "goal")  # docs/student.md#dreamer-baseline: the student's non-privileged inputs (+ the image with the camera)


@dataclass
class DreamerRunConfig:
    """Everything a Dreamer run needs; written as config.json beside the checkpoints (``wm_config`` is filled in
    when the run starts, :func:`resolve_config`)."""

    preset: str = "tiny"  # size and recipe (DREAMER_PRESETS)
    data: str | None = None  # clip file or folder (default: the embedded clips)
    assets: str | None = None  # object assets folder (objects/<name>/...)
    scene: str | None = None  # USD stage of one world (default: the object's)
    object_name: str | None = None  # object to track (one per run, as a specialist teacher)
    subjects: list[str] | None = None  # restrict to subject(s)
    device: str = "cpu"  # cpu, cuda:0, ...
    num_envs: int = 2  # simulated worlds
    iterations: int = 16  # total iterations (algorithm.horizon env steps + the gradient steps due, each)
    save_interval: int = 8  # save a checkpoint every K iterations
    seed: int = 0  # seeds the initial weights, the env and the replay's sampling
    solver: str = "mujoco_warp"  # physics solver (the teachers' default)
    object_mass_scale: float = 1.0  # object mass x K
    compile: bool = False  # torch.compile the env's task terms
    time_limit_s: float | None = None  # stop and save after the iteration that passes this wall time
    save_every_s: float | None = None  # also save when this much wall time passed since the last save
    action_mode: str = "absolute"  # HoiEnvConfig.action_mode (the teachers' default)
    residual_scale: float = 1.0  # HoiEnvConfig.residual_scale
    segments: str = "whole"  # whole clips or their still phases (dreamwarp.data.segments)
    still_max_speed: float = STILL_MAX_SPEED
    still_min_frames: int = STILL_MIN_FRAMES
    episode_length: int = 300  # D.4 rolloutLength: the episode cap, and the PSI window (ReferenceInitConfig)
    init: ReferenceInitConfig = field(default_factory=ReferenceInitConfig)  # RSI / PSI as a teacher's (D.5, D.6)
    wm_preset: str = "tiny"  # world-model preset (tiny, default, gpu), fitted to the env
    replay: ReplayConfig = field(default_factory=ReplayConfig)  # the one place of the replay settings
    algorithm: DreamerConfig = field(default_factory=DreamerConfig)
    wm_config: WorldModelConfig | None = None  # resolved: the preset's, reward head only, with ``replay``

    def __post_init__(self) -> None:
        if self.segments not in SEGMENT_MODES:
            raise ValueError(f"segments must be one of {SEGMENT_MODES}, got {self.segments!r}")
        for name in ("num_envs", "iterations", "save_interval", "episode_length"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.init.rollout_length != self.episode_length:  # one setting, one place
            self.init = dataclasses.replace(self.init, rollout_length=self.episode_length)
        if self.wm_config is not None and self.wm_config.replay != self.replay:
            self.wm_config = dataclasses.replace(self.wm_config, replay=self.replay)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> DreamerRunConfig:
        if name not in DREAMER_PRESETS:
            raise KeyError(f"unknown Dreamer preset {name!r}; choose one of {', '.join(DREAMER_PRESETS)}")
        base = cls(preset=name, **DREAMER_PRESETS[name]())
        return dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})

    def task_config(self, *, num_envs: int | None = None) -> TeacherRunConfig:
        """The teacher-run config of this run's task (clips, solver, actions, scene): same env, reward and terminations."""
        return TeacherRunConfig(data=self.data, assets=self.assets, scene=self.scene, object_name=self.object_name,
                                subjects=self.subjects, device=self.device, num_envs=num_envs or self.num_envs,
                                seed=self.seed, solver=self.solver, object_mass_scale=self.object_mass_scale,
                                compile=self.compile, action_mode=self.action_mode, residual_scale=self.residual_scale,
                                segments=self.segments, still_max_speed=self.still_max_speed,
                                still_min_frames=self.still_min_frames, init=self.init)

    def env_config(self, *, num_envs: int | None = None, init: ReferenceInitConfig | None = None,
                   terminations: TerminationConfig | None = None) -> HoiEnvConfig:
        """HoiEnv settings: the task's, camera on, only the proprio and goal groups (+ image), episodes capped."""
        term = terminations or TerminationConfig(rollout_length=self.episode_length)
        env = self.task_config(num_envs=num_envs).env_config(init=init or self.init, terminations=term)
        return dataclasses.replace(env, camera=True, groups=GROUPS)


def _tiny() -> dict[str, Any]:
    # ours: CPU tests. 2 envs x 16 steps an iteration and one gradient step of 4 x 8 sequences (train_ratio 1) from
    # the first iteration on (16 records per env > length + 1); episodes of at most 100 steps; small networks.
    return {"num_envs": 2, "iterations": 16, "save_interval": 8, "episode_length": 100, "wm_preset": "tiny",
            "replay": ReplayConfig(capacity=64, batch=4, length=8, train_ratio=1.0, warmup_env_steps=0),
            "algorithm": DreamerConfig(horizon=16, nets=DreamerNetConfig(actor_units=64, critic_units=64, cont_units=32))}


def _gpu_1k() -> dict[str, Any]:
    # 1024 envs as the gpu-1k student (equal env-step budgets), the DreamMimic world model (G.1, the student's
    # RSSM), v1's actor-critic (DreamerNetConfig / ImaginationConfig defaults) and batch 16 x 64 (v1 batch_size /
    # batch_length). Ours: 256 steps per env in the replay (262,144 steps, ~2 GB), train_ratio 1 (16 gradient
    # steps per iteration; v1 dmc 512 is out of reach at 1024 envs), warm-up 64 steps per env; iterations and
    # save cadence as the gpu-1k student (20,000; every 500 and every 10 minutes). Measure the split on the GPU.
    return {"num_envs": 1024, "iterations": 20_000, "save_interval": 500, "save_every_s": 600.0, "compile": True,
            "wm_preset": "default",
            "replay": ReplayConfig(capacity=256, batch=16, length=64, train_ratio=1.0, warmup_env_steps=64 * 1024),
            "algorithm": DreamerConfig(horizon=16)}


DREAMER_PRESETS = {"tiny": _tiny, "gpu-1k": _gpu_1k}


# ------------------------------------------------------------------------------------------ resolution and building
def world_model_config(cfg: DreamerRunConfig) -> WorldModelConfig:
    """The world model of a Dreamer run: ``wm_preset`` with the student env's sizes, the reward head only (raw
    predictions; no head feature is read), ``cfg.replay``."""
    from dreamwarp.learn.runners.student import new_world_model_config

    wm = new_world_model_config(cfg.wm_preset)
    heads = dataclasses.replace(wm.heads, reward=True, privileged=False, contact=False, obj_state=False)
    feature = dataclasses.replace(wm.feature, heads=False, predictions="raw")
    return dataclasses.replace(wm, heads=heads, feature=feature, replay=cfg.replay)


def resolve_config(cfg: DreamerRunConfig) -> DreamerRunConfig:
    """``cfg`` with ``wm_config`` filled in (idempotent); a UserError when a given one cannot read the env."""
    wm = cfg.wm_config if cfg.wm_config is not None else world_model_config(cfg)
    want = world_model_config(dataclasses.replace(cfg, wm_config=None))
    for name in ("prop_dim", "action_dim", "image_shape"):
        if getattr(wm, name) != getattr(want, name):
            raise UserError(f"the Dreamer run's world model has {name} {getattr(wm, name)}, the env gives "
                            f"{getattr(want, name)}")
    if not wm.heads.reward:
        raise UserError("the Dreamer run's world model needs its reward head (wm_config.heads.reward)")
    return dataclasses.replace(cfg, wm_config=wm)


def select_clips(cfg: DreamerRunConfig) -> list[HoiClip]:
    """The run's clips: its data, subjects and object, whole or cut to their still phases."""
    return teacher_clips(cfg.task_config())


def make_env(cfg: DreamerRunConfig, *, num_envs: int | None = None, init: ReferenceInitConfig | None = None,
             terminations: TerminationConfig | None = None, clips: list[HoiClip] | None = None) -> HoiEnv:
    """The run's HoiEnv (training and evaluation): camera on, proprio and goal groups + image."""
    clips = select_clips(cfg) if clips is None else clips
    return HoiEnv(cfg.env_config(num_envs=num_envs, init=init, terminations=terminations), clips, assets_dir=cfg.assets)


def train_dreamer(cfg: DreamerRunConfig, out: str | Path, *, resume: bool = False,
                  overwrite: bool = False) -> OnPolicyRunner:
    """Train (or continue) a Dreamer baseline in ``out``; returns the runner (``history``, ``interrupted``, ...).

    A fresh run refuses a folder that already holds one (``overwrite`` moves that aside). ``resume`` continues from
    the newest good checkpoint with the saved settings: ``cfg`` must agree with them except in :data:`RESUMABLE`
    (:class:`ResumeConflictError` otherwise)."""
    out = Path(out)
    prepare_run_folder(out, resume=resume, overwrite=overwrite, write=False)  # cheap refusals first
    cfg = resolve_config(cfg)
    found = None
    if resume:
        cfg, found = resume_run(saved_config(out, DreamerRunConfig), cfg, out)
    seed_everything(cfg.seed)
    assert cfg.wm_config is not None  # resolved
    world_model = WorldModel(cfg.wm_config)
    env = make_env(cfg)
    alg = Dreamer(world_model, cfg.algorithm, env.num_envs, env.device)
    prepare_run_folder(out, resume=resume, overwrite=overwrite)
    runner = OnPolicyRunner(env, alg, runner_config(cfg), log_dir=out, run_config=cfg)
    if found is not None:
        runner.load(found[0], found[1])
        log.info("resumed %s from %s at iteration %d", out, found[0].name, runner.iteration)
    runner.learn(cfg.iterations)
    return runner


def read_run_config(path: str | Path) -> DreamerRunConfig:
    """The DreamerRunConfig of a checkpoint's run folder (its config.json, read strictly)."""
    return config_beside(path, DreamerRunConfig, "Dreamer")


def load_dreamer(path: str | Path, device: str = "cpu") -> tuple[GaussianActor, WorldModel, DreamerRunConfig]:
    """Actor, world model (eval mode) and run config of a Dreamer checkpoint ``model_<it>.pt``; its own config must
    agree with config.json beside it (except :data:`RESUMABLE`), else a :class:`CheckpointError`."""
    path = Path(path)
    cfg, state = load_run_checkpoint(path, DreamerRunConfig, "Dreamer", device)
    if cfg.wm_config is None:
        raise CheckpointError(f"{path.parent / 'config.json'}: no wm_config (not a resolved Dreamer run config)")
    model = WorldModel(cfg.wm_config)
    actor = GaussianActor(cfg.wm_config.feat_dim, cfg.wm_config.action_dim, cfg.algorithm.nets)
    with weights_of(path, f"its actor or world model does not fit {path.parent / 'config.json'}"):
        alg = state["algorithm"]
        model.load_state_dict(alg["wm"])
        actor.load_state_dict(alg["ac"]["actor"])
    return actor.to(device).eval(), model.to(device).eval(), cfg
