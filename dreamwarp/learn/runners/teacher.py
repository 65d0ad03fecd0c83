# SPDX-License-Identifier: MIT
"""Building, training and loading a privileged teacher (PPO on HoiEnv's ``teacher`` group).

A run folder holds ``config.json`` (the resolved :class:`TeacherRunConfig`), ``model_<it>.pt``
checkpoints (atomic, each carrying the same config) and TensorBoard events. ``train_teacher(cfg)``
refuses a folder that already holds a run unless ``resume`` (continue from its newest good
checkpoint, with its saved settings: only the :data:`RESUMABLE` ones may change) or ``overwrite``
(move the old run aside) is set; ``load_teacher(path)`` rebuilds the policy of a checkpoint for
evaluation or distillation after checking that the checkpoint's own config agrees with config.json.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dreamwarp.assets.robot import RobotSpec
from dreamwarp.config_io import config_from_dict, config_to_dict
from dreamwarp.data.clip import HoiClip
from dreamwarp.data.dataset import clips_of_object, load_clips
from dreamwarp.data.segments import (
    SEGMENT_MODES,
    STILL_MAX_SPEED,
    STILL_MIN_FRAMES,
    apply_segments,
)
from dreamwarp.distributed import broadcast_module, setup
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig
from dreamwarp.learn.runners.checkpoint import (
    NoCheckpointError,
    load_latest_good,
    prepare_run_folder,
)
from dreamwarp.learn.runners.on_policy import OnPolicyRunner, seed_everything
from dreamwarp.learn.runners.run_settings import (  # noqa: F401 - ResumeConflictError, config_differences re-exported
    PATH_FIELDS,
    RESUMABLE,
    RUN_FLAGS,
    check_minibatch,
    ResumeConflictError,
    config_differences,
    load_run_checkpoint,
    resolved_paths,
    resume_run,
    runner_config,
    weights_of,
)
from dreamwarp.learn.runners.teacher_presets import get_preset
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig
from dreamwarp.sim.config import SimConfig
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.teacher_observation import TeacherObsConfig, teacher_obs_dim
from dreamwarp.tasks.terminations import TerminationConfig

log = logging.getLogger(__name__)

# command-line flag of a config field, where it is not "--" + the field name with dashes (the shared fields' from
# run_settings.RUN_FLAGS; RESUMABLE and PATH_FIELDS are run_settings', the same for every run type)
FLAGS = {**RUN_FLAGS, "ppo.learning_rate": "--lr", "network.actor_output_gain": "--actor-output-gain"}


@dataclass
class TeacherRunConfig:
    """Everything a teacher run needs; written as config.json beside the checkpoints."""

    preset: str = "tiny"  # size and recipe (dreamwarp.learn.runners.teacher_presets)
    data: str | None = None  # clip file or folder (default: the embedded clips)
    assets: str | None = None  # object assets folder (objects/<name>/...)
    scene: str | None = None  # USD stage of one world to train in (humanoid, object, ground; default: the object's shipped or authored scene)
    object_name: str | None = None  # object to train on (one per teacher: a specialist)
    subjects: list[str] | None = None  # restrict to subject(s), e.g. sub2
    device: str = "cpu"  # cpu, cuda:0, ...
    num_envs: int = 8  # simulated worlds (per rank under torchrun)
    iterations: int = 40  # total PPO iterations
    save_interval: int = 20  # save a checkpoint every K iterations
    seed: int = 0  # seeds the initial weights, the env and PPO (torchrun rank r: seed + r)
    solver: str = "mujoco_warp"  # mujoco_warp (default), steel, ...
    object_mass_scale: float = 1.0  # object mass x K
    compile: bool = False  # torch.compile the env's task terms (same numbers, fewer GPU kernel launches)
    time_limit_s: float | None = None  # stop and save after the iteration that passes this wall time
    save_every_s: float | None = None  # also save when this much wall time passed since the last save
    action_mode: str = "absolute"  # HoiEnvConfig.action_mode: "absolute" (docs/task.md#actions) or "residual"
    residual_scale: float = 1.0  # HoiEnvConfig.residual_scale
    robot: str = "smplx"  # the humanoid: smplx (default), g1 (Unitree G1 with hands) or g1-nohands (their asset in the assets folder)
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
                   compile=p.compile, save_every_s=p.save_every_s)
        return dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str | Path = "") -> TeacherRunConfig:
        """Inverse of :func:`~dreamwarp.config_io.config_to_dict`, strict: an unknown key or a mistyped value is a
        :class:`~dreamwarp.config_io.ConfigError` naming the dotted key (and ``where``, the file)."""
        return config_from_dict(cls, d, where=where or "TeacherRunConfig")

    def env_config(self, *, num_envs: int | None = None, init: ReferenceInitConfig | None = None,
                   terminations: TerminationConfig | None = None) -> HoiEnvConfig:
        sim = SimConfig(solver=self.solver, object_mass_scale=self.object_mass_scale, scene=self.scene)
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
             terminations: TerminationConfig | None = None, clips: list[HoiClip] | None = None,
             graph_step: bool = False) -> HoiEnv:
    clips = select_clips(cfg) if clips is None else clips
    env_cfg = cfg.env_config(num_envs=num_envs, init=init, terminations=terminations)
    if graph_step:
        env_cfg = dataclasses.replace(env_cfg, graph_step=True)
    return HoiEnv(env_cfg, clips, assets_dir=cfg.assets, robot=run_robot(cfg))


def run_robot(cfg: Any) -> RobotSpec:
    """The RobotSpec a run config names (``cfg.robot``; configs without the field: SMPL-X)."""
    from dreamwarp.assets.robots import get_robot

    return get_robot(getattr(cfg, "robot", "smplx"), getattr(cfg, "assets", None))


def make_policy(cfg: TeacherRunConfig) -> ActorCritic:
    robot = run_robot(cfg)
    return ActorCritic(teacher_obs_dim(TeacherObsConfig().for_robot(robot)), robot.num_dofs, cfg.network)


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        out.update(_flatten(v, key) if isinstance(v, dict) else {key: v})
    return out


def _flag(field: str, flags: dict[str, str] | None = None) -> str:
    return (FLAGS if flags is None else flags).get(field, "--" + field.split(".")[-1].replace("_", "-"))


def _config_from(d: Any, where: str | Path, cls: type = TeacherRunConfig) -> Any:
    d = resolved_paths(d, Path(where).parent, where) if where else d  # a pipeline's relative paths
    return config_from_dict(cls, d, where=where or cls.__name__)


def saved_config(out: str | Path, cls: type = TeacherRunConfig) -> Any:
    """The settings of the run in ``out``: its config.json, else the config its newest good checkpoint carries
    (read as ``cls``: the teacher's run config, or another run type's, e.g. the student's)."""
    out = Path(out)
    path = out / "config.json"
    if path.is_file():
        try:
            return _config_from(json.loads(path.read_text()), path, cls)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: malformed JSON ({e})") from e
    found = load_latest_good(out, "cpu", move_corrupt=False)
    if found is None or found[1].get("config") is None:
        raise NoCheckpointError(f"{out}: no config.json and no checkpoint that carries its run's config")
    log.warning("%s has no config.json: using the config saved in %s", out, found[0].name)
    return _config_from(found[1]["config"], found[0], cls)


def config_conflicts(saved: Any, given: dict[str, Any], free: tuple[str, ...] | set[str],
                     path_fields: tuple[str, ...] = PATH_FIELDS) -> list[tuple[str, Any, Any]]:
    """(dotted field, saved value, given value) of every explicit setting in ``given`` that is not in ``free`` and
    differs from the config ``saved``; a relative saved path compares as the absolute path it names from here. A
    given key that is no field of ``saved`` is a KeyError."""
    flat = _flatten(json.loads(json.dumps(config_to_dict(saved))))  # every saved field, dotted
    for k in path_fields:
        if flat.get(k) is not None:
            flat[k] = str(Path(flat[k]).expanduser().absolute())
    conflicts = []
    for k, v in given.items():
        if v is None or k in free:
            continue
        if k not in flat:
            raise KeyError(f"{k!r} is not a {type(saved).__name__} field")
        mine = json.loads(json.dumps(config_to_dict(v)))
        if mine != flat[k]:
            conflicts.append((k, flat[k], mine))
    return conflicts


def resume_config(out: str | Path, given: dict[str, Any], *, cls: type = TeacherRunConfig,
                  resumable: tuple[str, ...] = RESUMABLE, flags: dict[str, str] | None = None,
                  path_fields: tuple[str, ...] = PATH_FIELDS) -> Any:
    """The saved config of the run in ``out`` with the caller's explicit settings ``given`` (dotted field ->
    value, e.g. ``{"iterations": 500, "ppo.learning_rate": 1e-4}``). Only :data:`RESUMABLE` fields may differ
    from the saved ones: any other that differs is a :class:`ResumeConflictError` naming its flag. Other run types
    pass their config class, resumable fields, flag names and path fields (the student run does)."""
    prepare_run_folder(out, resume=True, write=False)  # NoCheckpointError naming the folder first
    saved = saved_config(out, cls)
    conflicts = config_conflicts(saved, given, resumable, path_fields)
    if conflicts:
        shown = "; ".join(f"{_flag(k, flags)} {new!r} (the run has {old!r})" for k, old, new in conflicts)
        raise ResumeConflictError(f"--resume continues {out} with its own settings and cannot change {shown}: drop "
                                  f"{'that flag' if len(conflicts) == 1 else 'those flags'}, or start a new run (another --out, "
                                  "or --overwrite)")
    return dataclasses.replace(saved, **{k: given[k] for k in resumable if given.get(k) is not None})


def train_teacher(cfg: TeacherRunConfig, out: str | Path, *, resume: bool = False, overwrite: bool = False,
                  init_from: str | Path | None = None, graph_step: bool = False) -> OnPolicyRunner:
    """Train (or continue) a teacher in ``out``; returns the runner (its ``history`` holds the stats, its
    ``interrupted`` the signal that stopped it, if one did).

    A fresh run refuses a folder that already holds one (``overwrite`` moves that aside to
    ``<out>.old-<UTC time>``). ``resume`` continues from the newest good checkpoint (a corrupt newer one
    is moved aside, with a warning) with the saved settings: ``cfg`` must agree with them except in the
    :data:`RESUMABLE` fields, which it sets (:class:`ResumeConflictError` otherwise). ``init_from`` (a continuation
    export, :mod:`~dreamwarp.learn.runners.teacher_init`) starts a new run from its weights and iteration; ``cfg`` is then
    :func:`~dreamwarp.learn.runners.teacher_init.init_config` of it. ``graph_step``: the env's whole control step in
    one CUDA graph (:mod:`dreamwarp.env.graph_step`; the same numbers as without, so it is no setting of the run and
    not saved: give it again on a resume)."""
    out = Path(out)
    ctx = setup(cfg.device)  # torchrun: one simulator per rank on cuda:LOCAL_RANK, gradients averaged
    if not resume:  # (a resume keeps the saved run's sizes)
        check_minibatch(cfg.num_envs, cfg.ppo.horizon, cfg.ppo.minibatch_size)  # before the folder and the env
    prepare_run_folder(out, resume=resume, overwrite=overwrite, write=ctx.is_main)  # checked on every rank alike
    if ctx.world_size > 1:
        torch.distributed.barrier()  # every rank checked the folder before any rank writes a run file into it
    found = None
    if resume:
        cfg, found = resume_run(saved_config(out), cfg, out, None if ctx.world_size == 1 else ctx.device,
                                move_corrupt=ctx.is_main)
        log.info("resuming with the saved config of %s", out)
    run_cfg = cfg
    if ctx.world_size > 1:
        cfg = dataclasses.replace(cfg, device=ctx.device, seed=cfg.seed + ctx.rank)
    seed_everything(run_cfg.seed)  # identical initial weights on every rank (then broadcast to be sure)
    policy = make_policy(cfg)
    broadcast_module(policy)
    env = make_env(cfg, graph_step=graph_step)
    alg = PPO(policy, dataclasses.replace(cfg.ppo, actor_group="teacher"), env.num_envs, env.device)
    runner = OnPolicyRunner(env, alg, runner_config(cfg, main=ctx.is_main), log_dir=out if ctx.is_main else None,
                            run_config=run_cfg)
    if found is not None:
        # ranks > 0: their own env state was never saved (rank 0 writes the checkpoints), so they keep their
        # own episodes and random streams rather than all replaying rank 0's
        runner.load(found[0], found[1], restore_env=ctx.is_main)
        log.info("resumed from %s at iteration %d", found[0], runner.iteration)
    elif init_from is not None:
        from dreamwarp.learn.runners.teacher_init import apply_init

        apply_init(alg, init_from)  # every rank loads the same file: the same weights everywhere
        log.info("continuing %s from iteration %d in a new run", init_from, runner.iteration)
    runner.learn(cfg.iterations)
    return runner


def load_teacher(path: str | Path, device: str = "cpu") -> tuple[ActorCritic, TeacherRunConfig]:
    """Policy and run config of a checkpoint file. The config is read from the run's config.json beside it
    and must agree with the one the checkpoint carries (except :data:`RESUMABLE` fields): a folder whose
    config.json belongs to another run is a :class:`CheckpointError`, not a silently different policy. A teacher written
    by ``dreamwarp export`` (:mod:`dreamwarp.learn.runners.teacher_export`) carries its config and loads on its own."""
    from dreamwarp.learn.runners.teacher_export import is_exported_teacher, load_exported_teacher

    path = Path(path)
    if is_exported_teacher(path):
        return load_exported_teacher(path, device)
    cfg, state = load_run_checkpoint(path, TeacherRunConfig, "teacher", device)
    policy = make_policy(cfg).to(device)
    with weights_of(path, f"its policy does not fit the network of {path.parent / 'config.json'}"):
        policy.load_state_dict(state["algorithm"]["policy"])
    policy.eval()
    return policy, cfg
