# SPDX-License-Identifier: MIT
"""The vision student's run (``dreamwarp train-student``; docs/student.md), composed as the teacher run is.

A run folder holds ``config.json`` (the resolved :class:`StudentRunConfig`), ``model_<it>.pt`` checkpoints and
``model_best.pt`` (the best by student episode return, :mod:`~dreamwarp.learn.runners.best_checkpoint`) (policy
with its normaliser, optimiser, PCG roles and ratio, the world model with its normalisers, optimiser, replay and
filter state, the env, the RNGs: :meth:`StudentDistillation.state_dict` through :class:`OnPolicyRunner`) and
``metrics.jsonl`` / TensorBoard events. ``train_student(cfg, out)`` refuses a folder that already holds a run unless
``resume`` (continue exactly, with the saved settings; only :data:`RESUMABLE` may change) or ``overwrite``.

Pieces (one env group per teacher):

* teachers: one ``train-teacher`` / ``train-generalist`` checkpoint, or several (one per object or subject). Each
  teacher gets its own :class:`HoiEnv` of ``num_envs / K`` worlds on the clips it was trained on (its object and
  subjects unless the run names others), concatenated by :class:`MultiObjectEnv`, whose ``specialist`` index picks
  each env's teacher in the :class:`TeacherEnsemble`. The student env is the teacher's (its robot, solver, action
  mapping, scene) with the camera on and the groups teacher, proprio, goal, privileged.
* robot (``robot``): the teachers' (:func:`resolve_config` refuses teachers of different robots, and a ``--robot``
  other than theirs). Its :class:`~dreamwarp.assets.robot.RobotSpec` sets the env, the camera (on its
  ``camera_mount_body`` with its DepthCameraConfig overrides: the G1's d435_link) and every size: the policy's
  proprio, goal and action widths (:func:`policy_sizes`) and the world model's prop, action, image and IG sizes
  (:func:`world_model_dims`).
* world model: warm-started from a ``train-wm`` run (``world_model``; its head normalisers frozen from the start,
  docs/student.md#world-model-in-the-loop), or a new one of ``wm_preset`` with the env's sizes; :class:`OnlineWorldModel` trains it online
  (``wm_mode="online"``) or keeps it frozen. A new world model hands the student its head predictions in raw target
  units and keeps its normalisers updating (ours): frozen after its first update they hold the statistics of one
  batch of a few envs (std floored at 1 cm), and its privileged and object-state losses then grew from ~200 to
  ~4,500 within two updates on the tiny preset, while raw predictions keep their meaning however the statistics move.
* observation roles: student = [proprio | goal | phi] (phi from the world model's filter of [proprio | goal], the
  image and the executed action); teacher = the ``teacher`` group; the world model's head targets = ``privileged``.
* features (``features``): the world model's phi (``wm``, DreamMimic) or, for the direct visual baselines
  (docs/student.md#direct-visual-students), the image itself embedded by an encoder trained with the policy (``resnet18``, ``cnn``, ``vit``:
  :class:`DirectStudentPolicy`, ``encoder`` its sizes; no world model is built). ``algorithm.signal`` is the training
  signal (dagger+rl, dagger, rl: :mod:`dreamwarp.learn.algorithms.student_distillation`).
* the reference-buffer curriculum (docs/student.md#reference-buffer-curriculum): ``init.student_only`` (on by default) lets only student-driven
  envs update the PSI slots (the runner passes ``alg.psi_eligible`` to ``HoiEnv.step``); all envs sample from them.

Presets: ``tiny`` (CPU, embedded clips, minutes: small networks, the c_RL warm-up and ramp and the world model's
warm-up scaled so that every phase runs within a few iterations) and ``gpu-1k`` (E.2: 1024 envs, horizon 16,
minibatch 4096, 6 mini-epochs, Adam 2e-5, c_RL 0 up to iteration 5000 then a 2000-iteration ramp to 0.1).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dreamwarp.assets.robot import RobotSpec
from dreamwarp.assets.robots import DEFAULT_ROBOT, ROBOT_NAMES, get_robot
from dreamwarp.config_io import config_to_dict, replace_fields
from dreamwarp.data.clip import HoiClip
from dreamwarp.data.segments import SEGMENT_MODES, STILL_MAX_SPEED, STILL_MIN_FRAMES
from dreamwarp.distributed import (
    DistContext,
    barrier,
    broadcast_module,
    setup,
    shard,
    stop_together,
)
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.env.multi_object_env import MultiObjectEnv
from dreamwarp.errors import UserError
from dreamwarp.learn.algorithms.distillation import TeacherEnsemble
from dreamwarp.learn.algorithms.ppo import PPOConfig
from dreamwarp.learn.algorithms.rl_schedule import RLCoefSchedule
from dreamwarp.learn.algorithms.student_distillation import (
    StudentDistillation,
    StudentDistillationConfig,
)
from dreamwarp.learn.runners import run_settings
from dreamwarp.learn.runners.best_checkpoint import BestCheckpointRunner
from dreamwarp.learn.runners.student_sizes import (  # noqa: F401 - re-exported (the run's sizes)
    GOAL_OBJECT_DIM,
    OBJ_STATE_DIM,
    check_world_model,
    new_world_model_config,
    observation_dims,
    policy_sizes,
    world_model_dims,
)
from dreamwarp.learn.runners.checkpoint import CheckpointError, prepare_run_folder
from dreamwarp.learn.runners.on_policy import OnPolicyRunner, seed_everything
from dreamwarp.learn.runners.reference import (
    check_reference,
    clip_source,
    ensure_reference,
    mocap_clips,
)
from dreamwarp.learn.runners.run_settings import (  # noqa: F401 - RESUMABLE re-exported (train-student)
    RESUMABLE,
    RUN_FLAGS,
    check_minibatch,
    config_beside,
    config_differences,
    load_run_checkpoint,
    resume_run,
    runner_config,
    weights_of,
)
from dreamwarp.learn.runners.teacher import TeacherRunConfig, load_teacher, saved_config
from dreamwarp.learn.runners.teacher import select_clips as teacher_clips
from dreamwarp.learn.world_model.online import OnlineWMConfig
from dreamwarp.models.direct_student import DirectStudentPolicy, direct_policy_config
from dreamwarp.models.image_encoders import FEATURES, ImageEncoderConfig
from dreamwarp.models.student_policy import StudentPolicy, StudentPolicyConfig
from dreamwarp.models.wm_config import WorldModelConfig
from dreamwarp.models.world_model import WorldModel
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig

log = logging.getLogger(__name__)

# command-line flag of a config field, where it is not "--" + the field name with dashes (the shared fields' from
# run_settings.RUN_FLAGS; RESUMABLE, the settings a resume may change, is run_settings', as every run type's)
FLAGS = {**RUN_FLAGS, "teachers": "--teacher", "world_model": "--world-model", "wm_mode": "--wm",
         "algorithm.pcg.mode": "--schedule", "algorithm.ppo.learning_rate": "--lr",
         "init.student_only": "--psi-student-only", "algorithm.signal": "--signal"}
PATH_FIELDS = (*run_settings.PATH_FIELDS, "world_model", "reference_data")  # stored as absolute paths by the command line
WM_MODES = ("online", "frozen")
TRAIN_GROUPS = ("teacher", "proprio", "goal", "privileged")  # docs/student.md#run (the image group comes with the camera)
EVAL_GROUPS = ("proprio", "goal")  # what the student reads (+ image); no teacher or privileged group is built
STUDENT_HYBRID_PROB = 0.5  # DreamMimic / InterMimic students' hybrid_init_prob (docs/training.md#the-student)


@dataclass
class StudentRunConfig:
    """Everything a student run needs; written as config.json beside the checkpoints. Fields left None are taken
    from the teacher(s) or the world model when the run starts (:func:`resolve_config`), so config.json is complete."""

    preset: str = "tiny"  # size and recipe (STUDENT_PRESETS)
    teachers: list[str] = field(default_factory=list)  # teacher checkpoint(s) model_<it>.pt; several: one env group each
    world_model: str | None = None  # train-wm run folder to warm-start the world model from (default: a new one)
    wm_preset: str = "tiny"  # world-model preset of a new world model (tiny, default, gpu)
    wm_mode: str = "online"  # online: the world model keeps training on the student's experience (G.3); frozen
    features: str = "wm"  # the policy's features: wm (the world model's phi) or a direct image encoder (resnet18, cnn, vit)
    data: str | None = None  # clip file or folder (default: the teachers' data)
    # the clips the student tracks and is scored against (E_r): mocap (data's) or retarget (the teachers' corrected
    # states, dreamwarp retarget; dreamwarp.learn.runners.reference)
    reference: str = "mocap"
    reference_data: str | None = None  # retargeted clip folder (default with retarget: RUN/reference/, made from the teachers)
    assets: str | None = None  # object assets folder (objects/<name>/...; default: the teachers')
    scene: str | None = None  # USD stage of one world (default: the teachers' when they share one, else each its own)
    object_name: str | None = None  # object (default: the teacher's; several teachers: each its own)
    subjects: list[str] | None = None  # restrict to subject(s) (default: each teacher's own)
    device: str = "cpu"  # cpu, cuda:0, ...
    num_envs: int = 4  # simulated worlds in all, split evenly over the teachers
    iterations: int = 16  # total iterations (one rollout of horizon steps + one update each)
    save_interval: int = 8  # save a checkpoint every K iterations
    seed: int = 0  # seeds the initial weights, the envs (teacher k's: seed + k), PCG and the world model's replay
    solver: str | None = None  # physics solver (default: the teachers')
    object_mass_scale: float = 1.0  # object mass x K
    # the humanoid (a name of dreamwarp.assets.robots.ROBOT_NAMES): the teachers' (they must share one); given, it must
    # be theirs. It sets the env, the camera mount and every observation and action size (resolve_config); None in an older config.json: smplx
    robot: str | None = None
    compile: bool = False  # torch.compile the env's task terms
    time_limit_s: float | None = None  # stop and save after the iteration that passes this wall time
    save_every_s: float | None = None  # also save when this much wall time passed since the last save
    action_mode: str | None = None  # HoiEnvConfig.action_mode (default: the teachers'; must be theirs)
    residual_scale: float | None = None  # HoiEnvConfig.residual_scale (default: the teachers')
    segments: str = "whole"  # whole clips or their still phases (dreamwarp.data.segments)
    still_max_speed: float = STILL_MAX_SPEED
    still_min_frames: int = STILL_MIN_FRAMES
    episode_length: int = 300  # D.4 rolloutLength: the episode cap, and the PSI window (ReferenceInitConfig)
    # 6.7 (student_only) and DreamMimic's / InterMimic's student start-frame mix: frame 0 with probability 0.5
    # (hybrid_init_prob; the teachers' 0.1), docs/training.md#the-student
    init: ReferenceInitConfig = field(default_factory=lambda: ReferenceInitConfig(student_only=True,
                                                                                  hybrid_init_prob=STUDENT_HYBRID_PROB))
    policy: StudentPolicyConfig = field(default_factory=StudentPolicyConfig)  # E.2 (dims set from the world model)
    encoder: ImageEncoderConfig = field(default_factory=ImageEncoderConfig)  # a direct student's encoder (docs/student.md#direct-visual-students)
    algorithm: StudentDistillationConfig = field(default_factory=StudentDistillationConfig)  # E.2, G.3, G.4
    wm_config: WorldModelConfig | None = None  # the world model's config (resolved: the WM run's or the preset's)
    wm_overrides: dict[str, Any] = field(default_factory=dict)  # dotted WorldModelConfig fields (ablations,
    # train/presets.py: {"heads.reward": False}): set on a new world model, required of a warm-started one
    # the run needs --world-model (a train-wm run) to warm-start from (gpu-1k: the paper's recipe); rows that train
    # their own world model from scratch set it off (docs/training.md#the-student). Direct students have none
    require_world_model: bool = False

    def __post_init__(self) -> None:
        if self.wm_mode not in WM_MODES:
            raise ValueError(f"wm_mode must be one of {WM_MODES}, got {self.wm_mode!r}")
        if self.features not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES}, got {self.features!r}")
        if self.segments not in SEGMENT_MODES:
            raise ValueError(f"segments must be one of {SEGMENT_MODES}, got {self.segments!r}")
        check_reference(self.reference, self.reference_data)
        if self.robot is not None and self.robot not in ROBOT_NAMES:
            raise ValueError(f"robot must be one of {ROBOT_NAMES}, got {self.robot!r}")
        for name in ("num_envs", "iterations", "save_interval", "episode_length"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        # one setting, one place: wm_mode decides algorithm.wm.train, episode_length the PSI window
        train = self.wm_mode == "online"
        if self.algorithm.wm.train != train:
            self.algorithm = dataclasses.replace(self.algorithm, wm=dataclasses.replace(self.algorithm.wm, train=train))
        if self.init.rollout_length != self.episode_length:
            self.init = dataclasses.replace(self.init, rollout_length=self.episode_length)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> StudentRunConfig:
        if name not in STUDENT_PRESETS:
            raise KeyError(f"unknown student preset {name!r}; choose one of {', '.join(STUDENT_PRESETS)}")
        base = cls(preset=name, **STUDENT_PRESETS[name]())
        return dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})

    def task_config(self, teacher: TeacherRunConfig | None = None, *, num_envs: int | None = None,
                    seed_offset: int = 0) -> TeacherRunConfig:
        """The teacher-run config describing this run's task (clips, solver, actions): the teacher's own (its scene
        and other env settings) with this run's data, clips, device and sizes."""
        base = teacher if teacher is not None else TeacherRunConfig()
        obj = self.object_name if self.object_name is not None else base.object_name
        mine = {"data": clip_source(self), "assets": self.assets, "object_name": obj, "device": self.device,
                "seed": self.seed + seed_offset, "num_envs": num_envs or self.num_envs,
                "subjects": self.subjects if self.subjects is not None else base.subjects,
                "scene": self.scene or base.scene, "solver": self.solver or base.solver,
                "object_mass_scale": self.object_mass_scale, "compile": self.compile,
                "action_mode": self.action_mode or base.action_mode,
                "residual_scale": self.residual_scale or base.residual_scale, "segments": self.segments,
                "robot": self.robot or base.robot,
                "still_max_speed": self.still_max_speed, "still_min_frames": self.still_min_frames}
        return dataclasses.replace(base, **mine)

    def env_config(self, teacher: TeacherRunConfig | None = None, *, num_envs: int | None = None, seed_offset: int = 0,
                   groups: tuple[str, ...] = TRAIN_GROUPS, init: ReferenceInitConfig | None = None,
                   terminations: TerminationConfig | None = None) -> HoiEnvConfig:
        """HoiEnv settings: the task's, camera on, the given groups, episodes capped at ``episode_length``."""
        term = terminations or TerminationConfig(rollout_length=self.episode_length)
        init = init or self.init
        env = self.task_config(teacher, num_envs=num_envs, seed_offset=seed_offset).env_config(terminations=term)
        return dataclasses.replace(env, camera=True, groups=groups, init=init)


def _tiny() -> dict[str, Any]:
    # ours: CPU tests in minutes. 4 envs x 16 steps per iteration; c_RL 0 up to iteration 8, then a 3-iteration ramp
    # (G.4's 5000 / 2000 x 0.0016); world-model updates after 128 env-steps (2 iterations; G.3: 8192); episodes of at
    # most 100 steps so that the embedded clips (185-261 frames) take part in the PSI curriculum (D.6: longer than
    # the rollout). Small networks and lr 1e-3, the scale of the tiny teacher's.
    return {"num_envs": 4, "iterations": 16, "save_interval": 8, "episode_length": 100, "wm_preset": "tiny",
            "policy": StudentPolicyConfig(prop_hidden=(64,), token_dim=32, layers=1, heads=2, ff_dim=64,
                                          actor_hidden=(64,), critic_hidden=(64,)),
            # direct students: ResNet-18 with torchvision's strided stem (16x less compute on the CPU), a small ViT
            "encoder": ImageEncoderConfig(resnet_stem="imagenet", vit_dim=32, vit_layers=1, vit_heads=2, vit_mlp=64),
            "algorithm": StudentDistillationConfig(
                ppo=PPOConfig.student(horizon=16, minibatch_size=32, mini_epochs=4, learning_rate=1e-3),
                rl=RLCoefSchedule().scaled(0.0016), wm=OnlineWMConfig(warmup_env_steps=128))}


def _gpu_1k() -> dict[str, Any]:
    # E.2 (DreamMimic's student): 1024 envs, horizon 16, minibatch 4096, 6 mini-epochs, Adam 2e-5, c_RL 5000 / 2000
    # (StudentDistillationConfig's defaults), the DreamMimic world model (G.1). Iterations and save cadence ours (as
    # the gpu-1k teacher: 20,000 iterations, a checkpoint every 500 and every 10 minutes).
    return {"num_envs": 1024, "iterations": 20_000, "save_interval": 500, "save_every_s": 600.0, "compile": True,
            "wm_preset": "default", "policy": StudentPolicyConfig(), "algorithm": StudentDistillationConfig(),
            "require_world_model": True, "reference": "retarget"}  # the teacher-corrected reference (docs/reference.md)


STUDENT_PRESETS = {"tiny": _tiny, "gpu-1k": _gpu_1k}


# ------------------------------------------------------------------------------------------ resolution
def student_robot(cfg: StudentRunConfig | TeacherRunConfig) -> RobotSpec:
    """The RobotSpec of a run config (its ``robot``; None, as in a config.json older than the field: SMPL-X), its
    asset looked up in the run's assets folder."""
    return get_robot(cfg.robot or DEFAULT_ROBOT, cfg.assets)


def _teachers_robot(cfg: StudentRunConfig, teachers: Sequence[TeacherRunConfig]) -> str:
    """The teachers' common robot (UserError naming the runs when they differ), which ``cfg.robot`` must be if given."""
    names = cfg.teachers if len(cfg.teachers) == len(teachers) else [f"teacher {k}" for k in range(len(teachers))]
    robots = [getattr(t, "robot", DEFAULT_ROBOT) or DEFAULT_ROBOT for t in teachers]
    if len(set(robots)) > 1:
        shown = ", ".join(f"{n} (robot {r})" for n, r in zip(names, robots))
        raise UserError(f"the teachers were trained on different robots: {shown}; a student learns one robot's "
                        "actions from teachers of that robot")
    if cfg.robot is not None and cfg.robot != robots[0]:
        raise UserError(f"--robot {cfg.robot}: the teacher{'s' if len(names) > 1 else ''} ({', '.join(names)}) "
                        f"{'were' if len(names) > 1 else 'was'} trained on robot {robots[0]}; the student must be "
                        "its teachers' robot (drop --robot or give theirs)")
    return robots[0]


def resolve_config(cfg: StudentRunConfig, teachers: Sequence[TeacherRunConfig]) -> StudentRunConfig:
    """``cfg`` with every None field taken from the teachers' configs or the world model (idempotent)."""
    if not teachers:
        raise UserError("a student run needs at least one teacher checkpoint (--teacher)")
    where = ", ".join(cfg.teachers) if cfg.teachers else "the teachers"

    def common(name: str) -> Any:
        values = {json.dumps(getattr(t, name)) for t in teachers}
        if len(values) > 1:
            raise UserError(f"the teachers ({where}) differ in {name} ({', '.join(sorted(values))}): give the "
                            f"student's own with --{name.replace('_', '-')}")
        return getattr(teachers[0], name)

    ch: dict[str, Any] = {"robot": _teachers_robot(cfg, teachers)}  # first: teachers of two robots differ in more
    for name in ("action_mode", "residual_scale"):  # the student acts in the teachers' action space
        mine, theirs = getattr(cfg, name), common(name)
        if mine is not None and mine != theirs:
            raise UserError(f"{name} {mine!r} differs from the teachers' {theirs!r}: the student's actions must mean "
                            "what the teachers' mean")
        ch[name] = theirs
    for name in ("data", "assets", "solver"):
        if getattr(cfg, name) is None:
            ch[name] = common(name)
    scenes = {t.scene for t in teachers}
    if cfg.scene is None and len(scenes) == 1:
        ch["scene"] = scenes.pop()
    objects = [t.object_name for t in teachers]
    if cfg.object_name is not None and len(teachers) > 1:
        raise UserError(f"--object with {len(teachers)} teachers: each teacher's env tracks its own object ({objects})")
    if cfg.object_name is not None and objects[0] is not None and cfg.object_name != objects[0]:
        raise UserError(f"--object {cfg.object_name!r}: the teacher was trained on object {objects[0]!r}")
    if cfg.object_name is None and len(set(objects)) == 1:
        ch["object_name"] = objects[0]
    robot = student_robot(dataclasses.replace(cfg, **ch))  # the teachers' robot, its asset in the run's assets folder
    sizes = policy_sizes(robot)
    p = cfg.policy
    if p.paper_prop_truncation and p.paper_prop_dim > sizes["proprio_dim"] + sizes["goal_horizons"] * sizes["goal_per_horizon"]:
        raise UserError(f"policy.paper_prop_truncation: DreamMimic's prop_dim {p.paper_prop_dim} is SMPL-X's; robot "
                        f"{robot.name} has {sizes['proprio_dim']} proprio + "
                        f"{sizes['goal_horizons'] * sizes['goal_per_horizon']} goal values")
    if cfg.features != "wm":
        return dataclasses.replace(cfg, **ch, **_direct_fields(cfg, robot))
    wm = cfg.wm_config
    goal_mode = cfg.policy.goal_mode
    if wm is None:
        if cfg.world_model is not None:
            from dreamwarp.learn.world_model.run import saved_config as saved_wm_config

            # feature.* only choose what phi holds (not how the model trains): a warm start takes them from the run
            wm = _with_overrides(saved_wm_config(cfg.world_model), _feature_overrides(cfg.wm_overrides))
        else:  # raw predictions: see the module docstring
            if cfg.require_world_model:
                raise UserError(missing_world_model(cfg))
            if cfg.wm_mode == "frozen":
                log.warning("--wm frozen without --world-model: the student reads a world model that never trains")
            wm = new_world_model_config(cfg.wm_preset, robot, goal_mode)
            wm = dataclasses.replace(wm, feature=dataclasses.replace(wm.feature, predictions="raw"))
            wm = _with_overrides(wm, cfg.wm_overrides)
        ch["wm_config"] = wm
    _check_overrides(wm, cfg.wm_overrides, cfg.world_model or "the run's wm_config")
    check_world_model(wm, cfg.world_model or f"world-model preset {cfg.wm_preset}", robot, goal_mode)
    dims = StudentPolicyConfig.for_world_model(wm)
    ch["policy"] = cfg.policy.replace(**sizes, latent_source=dims.latent_source, latent_dim=dims.latent_dim,
                                      pred_dim=dims.pred_dim)
    if cfg.world_model is None and cfg.algorithm.wm.freeze_head_normalizers == "start":
        # a new world model has no head statistics to freeze: they keep updating (see the module docstring)
        a = cfg.algorithm
        ch["algorithm"] = dataclasses.replace(a, wm=dataclasses.replace(a.wm, freeze_head_normalizers="never"))
    return dataclasses.replace(cfg, **ch)


def _direct_fields(cfg: StudentRunConfig, robot: RobotSpec) -> dict[str, Any]:
    """A direct student's resolved fields: no world model, the policy's dims from the robot and its encoder."""
    if cfg.world_model is not None or cfg.wm_config is not None or cfg.wm_overrides:
        raise UserError(f"--features {cfg.features}: a direct student has no world model (drop --world-model and the "
                        "world-model settings)")
    c, h, w = world_model_dims(robot)["image_shape"]
    e = cfg.encoder
    if (e.image_channels, e.image_size, e.image_size) != (c, h, w):
        raise UserError(f"encoder: images of {e.image_channels} x {e.image_size} x {e.image_size}, the student camera "
                        f"gives {c} x {h} x {w}")
    return {"policy": direct_policy_config(cfg.policy.replace(**policy_sizes(robot)), cfg.features, e)}


def build_policy(cfg: StudentRunConfig) -> StudentPolicy:
    """The student network of a resolved config: the world-model student or a direct one (``features``)."""
    if cfg.features == "wm":
        return StudentPolicy(cfg.policy)
    return DirectStudentPolicy(cfg.policy, cfg.features, cfg.encoder)


def _feature_overrides(overrides: dict[str, Any]) -> dict[str, Any]:
    """The ``feature.*`` entries of ``wm_overrides`` (what phi holds; the trained weights do not depend on them)."""
    return {k: v for k, v in overrides.items() if k.startswith("feature.")}


def missing_world_model(cfg: StudentRunConfig) -> str:
    """The one-line error of a run whose preset needs ``--world-model`` and got none."""
    return (f"preset {cfg.preset}: the paper's student warm-starts its world model from a train-wm run: give "
            "--world-model RUN (dreamwarp record-rollouts TEACHER, then dreamwarp train-wm --rollouts ...), or "
            "--no-require-world-model to train a new one from scratch (the rows that do: dreamwarp presets, "
            "docs/training.md#the-student)")


def _with_overrides(wm: WorldModelConfig, overrides: dict[str, Any]) -> WorldModelConfig:
    try:
        return replace_fields(wm, overrides)
    except KeyError as e:
        raise UserError(f"wm_overrides: {e.args[0]}") from e


def _check_overrides(wm: WorldModelConfig, overrides: dict[str, Any], where: str) -> None:
    """UserError naming ``where`` when the world model lacks a setting of ``wm_overrides`` (a warm start from a world
    model trained otherwise, or a config.json edited by hand)."""
    for key, want in overrides.items():
        have: Any = wm
        for part in key.split("."):
            if not hasattr(have, part):
                raise UserError(f"wm_overrides: WorldModelConfig has no field {key!r}")
            have = getattr(have, part)
        if json.dumps(config_to_dict(have)) != json.dumps(config_to_dict(want)):
            raise UserError(f"{where}: the world model has {key} = {have!r}, the run asks {want!r} (wm_overrides): "
                            "warm-start from a world model trained with it, or train a new one")


# ------------------------------------------------------------------------------------------ building
def select_clips(cfg: StudentRunConfig, teacher: TeacherRunConfig | None = None) -> list[HoiClip]:
    """The clips of one env: the run's data, of the teacher's object and subjects (or the run's own)."""
    return teacher_clips(cfg.task_config(teacher))


def make_env(cfg: StudentRunConfig, *, num_envs: int | None = None, init: ReferenceInitConfig | None = None,
             terminations: TerminationConfig | None = None, clips: list[HoiClip] | None = None,
             groups: tuple[str, ...] = EVAL_GROUPS) -> HoiEnv:
    """One student HoiEnv of the run's object (evaluation; camera on, ``groups`` plus the image)."""
    clips = select_clips(cfg) if clips is None else clips
    env_cfg = cfg.env_config(num_envs=num_envs, groups=groups, init=init, terminations=terminations)
    teacher = mocap_clips(cfg) if "teacher" in groups else None  # a teacher group reads the MoCap (docs/reference.md)
    return HoiEnv(env_cfg, clips, assets_dir=cfg.assets, robot=student_robot(cfg), teacher_clips=teacher)


def split_envs(total: int, parts: int) -> list[int]:
    """``total`` envs over ``parts`` teachers, as evenly as possible (the first ones get the remainder)."""
    if total < parts:
        raise UserError(f"--num-envs {total} is fewer than the {parts} teachers (one env group each)")
    return [total // parts + (1 if i < total % parts else 0) for i in range(parts)]


def make_train_env(cfg: StudentRunConfig, teachers: Sequence[TeacherRunConfig],
                   ctx: DistContext | None = None) -> HoiEnv | MultiObjectEnv:
    """The training env: one HoiEnv per teacher (its clips, camera on, TRAIN_GROUPS); several in a MultiObjectEnv.
    Under torchrun each rank takes its share of every teacher's clips (``ctx``; None: one process, all clips)."""
    ctx = ctx or DistContext()
    robot = student_robot(cfg)  # the teachers' (resolve_config)
    envs = []
    for k, (t, n) in enumerate(zip(teachers, split_envs(cfg.num_envs, len(teachers)))):
        env_cfg = cfg.env_config(t, num_envs=n, seed_offset=k)
        clips = shard(select_clips(cfg, t), ctx, f"clips of teacher {k}")
        envs.append(HoiEnv(env_cfg, clips, assets_dir=cfg.assets, robot=robot, teacher_clips=mocap_clips(cfg, t)))
    return envs[0] if len(envs) == 1 else MultiObjectEnv(envs)


def load_warm_start(cfg: StudentRunConfig, model: WorldModel) -> None:
    """Load the weights (and head normalisers) of the train-wm run ``cfg.world_model`` into ``model``."""
    from dreamwarp.learn.world_model.run import load_world_model

    trained, _ = load_world_model(cfg.world_model, "cpu")
    diffs = config_differences(trained.cfg, cfg.wm_config, ignore=("compile", "feature"))  # feature: phi's parts
    if diffs:
        shown = "; ".join(f"{k}: {b!r} (the run has {a!r})" for k, a, b in diffs[:5])
        raise UserError(f"{cfg.world_model}: its config differs from the run's world model ({shown})")
    model.load_state_dict(trained.state_dict())


def train_student(cfg: StudentRunConfig, out: str | Path, *, resume: bool = False,
                  overwrite: bool = False) -> OnPolicyRunner:
    """Train (or continue) a student in ``out``; returns the runner (``history``, ``interrupted``, ``last_saved``).

    A fresh run refuses a folder that already holds one (``overwrite`` moves that aside). ``resume`` continues from
    the newest good checkpoint with the saved settings: ``cfg`` must agree with them except in :data:`RESUMABLE`
    (:class:`~dreamwarp.learn.runners.teacher.ResumeConflictError` otherwise).

    Under ``torchrun`` (``train/student.py``) every rank runs ``num_envs`` envs of its own share of each teacher's clips
    (:func:`dreamwarp.distributed.shard`) on ``cuda:LOCAL_RANK`` with seed ``seed + rank x teachers``, from the same
    initial policy and world model; the policy's and the world model's gradients and normaliser statistics are
    averaged over ranks, so they stay one model. PCG's ratio rho and its reward EMAs are each rank's own (they move
    every env step; pooling them would cost a collective per step); a checkpoint holds rank 0's. Rank 0 writes the
    folder (and its reference/: retarget beforehand for data that takes longer than the process group's timeout),
    logs and checkpoints; a resume gives ranks > 0 fresh episodes; an error on one rank stops every rank with it."""
    ctx = setup(cfg.device)
    with stop_together():
        return _train_student(cfg, Path(out), ctx, resume, overwrite)


def _train_student(cfg: StudentRunConfig, out: Path, ctx: DistContext, resume: bool, overwrite: bool) -> OnPolicyRunner:
    prepare_run_folder(out, resume=resume, overwrite=overwrite, write=False)  # cheap refusals first
    saved = saved_config(out, StudentRunConfig) if resume else None
    if saved is not None and saved.robot is None:  # a run from before the robot field: SMPL-X
        saved = dataclasses.replace(saved, robot=DEFAULT_ROBOT)
    if saved is not None and not cfg.teachers:
        cfg = dataclasses.replace(cfg, teachers=saved.teachers)
    if saved is not None and cfg.reference == saved.reference and cfg.reference_data is None:
        cfg = dataclasses.replace(cfg, reference_data=saved.reference_data)  # the folder the run made
    loaded = [load_teacher(p, ctx.device) for p in cfg.teachers]
    teacher_cfgs = [c for _, c in loaded]
    cfg = resolve_config(cfg, teacher_cfgs)
    if saved is None:  # before the folder and the envs (a resume keeps the saved run's sizes)
        check_minibatch(cfg.num_envs, cfg.algorithm.ppo.horizon, cfg.algorithm.ppo.minibatch_size)
    found = None
    if saved is not None:
        cfg, found = resume_run(saved, cfg, out, ctx.device, move_corrupt=ctx.is_main)
    if ctx.is_main:
        prepare_run_folder(out, resume=resume, overwrite=overwrite)
        cfg = ensure_reference(cfg, out)  # --reference retarget: the teachers' retarget into RUN/reference/ if none given
    barrier()  # torchrun: the folder and its reference/ are ready before another rank reads them
    cfg = ensure_reference(cfg, out, make=False)
    # config.json and the checkpoints name a pipeline folder's files relative to the run (run_settings.stored_paths)
    run_cfg = run_settings.stored_paths(cfg, out)
    cfg = dataclasses.replace(cfg, device=ctx.device, seed=cfg.seed + ctx.rank * len(loaded))
    seed_everything(run_cfg.seed)  # the same initial weights on every rank (then broadcast to be sure)
    world_model = WorldModel(cfg.wm_config) if cfg.wm_config is not None else None  # None: a direct student
    if world_model is not None and cfg.world_model is not None and found is None:
        load_warm_start(cfg, world_model)
    policy = build_policy(cfg)
    for module in (policy, world_model):
        if module is not None:
            broadcast_module(module)
    env = make_train_env(cfg, teacher_cfgs, ctx)
    ensemble = TeacherEnsemble([p for p, _ in loaded])
    alg = StudentDistillation(policy, world_model, ensemble, cfg.algorithm, env.num_envs, env.device)
    runner = BestCheckpointRunner(env, alg, runner_config(cfg, main=ctx.is_main), log_dir=out if ctx.is_main else None,
                                  run_config=run_cfg)  # model_best.pt beside model_<it>.pt
    if found is not None:
        runner.load(found[0], found[1], restore_env=ctx.is_main)  # ranks > 0: rank 0's envs were saved, not theirs
        if not ctx.is_main:
            alg.reset_episodes()  # their envs start from reset(): the filter restarts
        log.info("resumed %s from %s at iteration %d", out, found[0].name, runner.iteration)
    runner.learn(cfg.iterations)
    return runner


def read_run_config(path: str | Path) -> StudentRunConfig:
    """The StudentRunConfig of a checkpoint's run folder (its config.json, read strictly)."""
    return config_beside(path, StudentRunConfig, "student")


def load_student(path: str | Path, device: str = "cpu") -> tuple[StudentPolicy, WorldModel | None, StudentRunConfig]:
    """Policy, world model (eval mode; None for a direct student) and run config of a student checkpoint ``model_<it>.pt``. The checkpoint's own
    config must agree with config.json beside it (except :data:`RESUMABLE`), else a :class:`CheckpointError`."""
    path = Path(path)
    cfg, state = load_run_checkpoint(path, StudentRunConfig, "student", device)
    if cfg.wm_config is None and cfg.features == "wm":
        raise CheckpointError(f"{path.parent / 'config.json'}: no wm_config (not a resolved student run config)")
    policy = build_policy(cfg)
    model = WorldModel(cfg.wm_config) if cfg.wm_config is not None else None
    with weights_of(path, f"its policy or world model does not fit {path.parent / 'config.json'}"):
        alg = state["algorithm"]
        policy.load_state_dict(alg["policy"])
        wm = alg["student"]["wm"]
        if model is not None:
            model.load_state_dict(wm["trainer"]["model"] if wm.get("trainer") is not None else wm["model"])
    return policy.to(device).eval(), (model.to(device).eval() if model is not None else None), cfg


