# SPDX-License-Identifier: MIT
"""A teacher checkpoint rolled out for viewing (``dreamwarp view``): the env it is shown in and its actor.

The env is the run's HoiEnv (its data, object, solver, action mode) with the camera on, so the recording
also holds the depth and segmentation images a student would see. Evaluation mode
(docs/task.md#evaluation, as :func:`dreamwarp.eval.evaluate.evaluate_policy`): one env per clip, started on
the clip's first frame, rollout length 1000, no auto-reset, the policy's deterministic mean. Auto-reset mode:
the run's own initialisation (RSI / PSI) and terminations, as in training, with the deterministic mean.

Teacher runs (train-teacher, train-generalist: a :class:`~dreamwarp.learn.runners.teacher.TeacherRunConfig`
in config.json) only; a student run is viewed by :func:`dreamwarp.viz.student_rollout.view_student`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import torch

from dreamwarp.data.clip import ClipError, HoiClip
from dreamwarp.env.hoi_env import HoiEnv
from dreamwarp.errors import UserError
from dreamwarp.eval.evaluate import EVAL_ROLLOUT_LENGTH
from dreamwarp.learn.runners.teacher import TeacherRunConfig, load_teacher, select_clips
from dreamwarp.models.actor_critic import ActorCritic
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig
from dreamwarp.viz.rollout_record import Actor, RolloutRecord, record_rollout

AUTO_RESET_STEPS = 300  # default rollout length of the auto-reset mode (a training episode's rolloutLength)


@dataclass
class TeacherView:
    """A recorded teacher rollout and the env it ran in (its ``asset.mesh`` draws the object)."""

    record: RolloutRecord
    env: HoiEnv
    checkpoint: Path


def check_teacher_run(checkpoint: str | Path) -> None:
    """Refuse a checkpoint (or run folder) whose run's config.json is not a teacher run's, e.g. a student run's,
    naming the keys a teacher run has not. A missing or unreadable config.json is left to the checkpoint checks."""
    path = Path(checkpoint)
    cfg_file = (path if path.is_dir() else path.parent) / "config.json"
    try:
        cfg = json.loads(cfg_file.read_text())
    except (OSError, ValueError):
        return
    known = {f.name for f in dataclasses.fields(TeacherRunConfig)}
    unknown = sorted(set(cfg) - known) if isinstance(cfg, dict) else []
    if unknown:
        kind = "a student run's" if {"teachers", "algorithm"} <= set(cfg) or any("student" in k for k in cfg) else "not a teacher run's"
        raise UserError(f"{path}: its config.json is {kind} ({', '.join(unknown[:4])}{' ...' if len(unknown) > 4 else ''} are no "
                        "teacher settings): view_teacher takes teacher checkpoints (train-teacher / train-generalist "
                        "runs); a student's is viewed by dreamwarp.viz.student_rollout.view_student")


def choose_clips(clips: list[HoiClip], names: list[str] | None, count: int | None) -> list[HoiClip]:
    """The clips called ``names`` (in that order), else the first ``count`` (all if None)."""
    if names:
        by_name = {c.name: c for c in clips}
        missing = [n for n in names if n not in by_name]
        if missing:
            shown = ", ".join(sorted(by_name)[:20]) + (" ..." if len(by_name) > 20 else "")
            raise ClipError(f"no clip named {', '.join(missing)} in the run's data; available: {shown}")
        return [by_name[n] for n in names]
    return clips if count is None else clips[:count]


def view_env(cfg: TeacherRunConfig, clips: list[HoiClip], *, num_envs: int, auto_reset: bool, camera: bool = True) -> HoiEnv:
    """The run's env on ``clips``: evaluation settings, or the run's own with ``auto_reset``; camera on unless told."""
    init = cfg.init if auto_reset else ReferenceInitConfig(mode="start", psi=1)
    term = TerminationConfig() if auto_reset else TerminationConfig(rollout_length=EVAL_ROLLOUT_LENGTH)
    env_cfg = dataclasses.replace(cfg.env_config(num_envs=num_envs, init=init, terminations=term), camera=camera)
    from dreamwarp.learn.runners.teacher import run_robot

    return HoiEnv(env_cfg, clips, assets_dir=cfg.assets, robot=run_robot(cfg))  # the run's robot (config field robot)


def teacher_actor(policy: ActorCritic) -> Actor:
    """The policy's deterministic mean on the ``teacher`` group."""
    return lambda obs: policy.act(obs["teacher"], deterministic=True).mu


def rollout_steps(env: HoiEnv, steps: int | None, auto_reset: bool) -> int:
    """Steps to run: ``steps`` (default 300) with auto-reset; else up to the longest clip, at most ``steps`` (default 1000)."""
    if auto_reset:
        return steps or AUTO_RESET_STEPS
    return min(steps or EVAL_ROLLOUT_LENGTH, int(env.motion.lengths.max()))


@torch.no_grad()
def view_teacher(checkpoint: str | Path, *, clip_names: list[str] | None = None, steps: int | None = None,
                 auto_reset: bool = False, num_envs: int | None = None, camera: bool = True, device: str = "cpu",
                 data: str | None = None, assets: str | None = None, object_name: str | None = None,
                 solver: str | None = None) -> TeacherView:
    """Roll a teacher checkpoint out (see the module docstring) and record it. Evaluation mode: one env per clip
    (``clip_names``, else the first ``num_envs`` clips, default 1); auto-reset: ``num_envs`` envs (default 1) on
    the chosen clips (default all of the run's). ``solver``: the Newton solver to roll out under (default the run's;
    the same PD gains and time steps)."""
    check_teacher_run(checkpoint)
    policy, cfg = load_teacher(checkpoint, device)
    cfg = dataclasses.replace(cfg, device=device, compile=False, data=data if data is not None else cfg.data,
                              assets=assets if assets is not None else cfg.assets,
                              object_name=object_name if object_name is not None else cfg.object_name,
                              solver=solver if solver is not None else cfg.solver)
    clips = select_clips(cfg)
    if auto_reset:
        chosen, n = choose_clips(clips, clip_names, None), num_envs or 1
    else:
        chosen = choose_clips(clips, clip_names, num_envs or 1)
        if clip_names and num_envs is not None and num_envs != len(chosen):
            raise UserError(f"--num-envs {num_envs} with {len(chosen)} --clip: the evaluation mode runs one env per clip "
                            "(leave --num-envs out, or use --auto-reset)")
        n = len(chosen)
    env = view_env(cfg, chosen, num_envs=n, auto_reset=auto_reset, camera=camera)
    record = record_rollout(env, teacher_actor(policy), rollout_steps(env, steps, auto_reset),
                            mode="auto_reset" if auto_reset else "eval")
    return TeacherView(record, env, Path(checkpoint))
