# SPDX-License-Identifier: MIT
"""A student checkpoint rolled out for viewing (``dreamwarp view``, ``dreamwarp demo``).

The student acts through :class:`~dreamwarp.eval.policy_adapter.StudentAdapter` (the world model's filter on
proprio + goal + the camera image, then its deterministic mu_S) in the run's student env (camera on, groups
proprio and goal), in the evaluation or the auto-reset mode of :mod:`dreamwarp.viz.teacher_rollout`. Besides
what every rollout records (the images the student sees: depth, object mask, segmentation), each frame
records the world model's view of it, computed from the filter state the student acted on at that frame:

* ``predicted_object``: the object-state head's pose [7] (position, unit quaternion xyzw), drawn beside the
  simulated object;
* ``reconstructed_depth`` / ``reconstructed_object_mask``: the decoder's image [2, H, W] of the posterior;
* ``world_model``: the predicted object's position error (m) against the simulator's and the contact head's
  probability, beside the simulated object-contact flag.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from dreamwarp.env.hoi_env import HoiEnv
from dreamwarp.errors import UserError
from dreamwarp.eval.evaluate import EVAL_ROLLOUT_LENGTH
from dreamwarp.eval.policy_adapter import StudentAdapter
from dreamwarp.learn.runners.student import EVAL_GROUPS, StudentRunConfig, load_student
from dreamwarp.learn.runners.student import make_env as student_env
from dreamwarp.learn.runners.student import select_clips as student_clips
from dreamwarp.models.student_policy import StudentPolicy
from dreamwarp.models.world_model import WorldModel
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig
from dreamwarp.viz.rollout_record import ExtraStream, RolloutRecord, record_rollout
from dreamwarp.viz.teacher_rollout import choose_clips, rollout_steps

WM_SERIES = ("predicted object position error (m)", "predicted contact probability", "object contact (sim)")


def student_extras(depth_meter: float, reconstruction: bool = True) -> dict[str, ExtraStream]:
    """The extra streams a student rollout records (see the module docstring)."""
    out = {"predicted_object": ExtraStream("object_pose"), "world_model": ExtraStream("scalars", names=WM_SERIES)}
    if reconstruction:
        out |= {"reconstructed_depth": ExtraStream("depth", meter=depth_meter),
                "reconstructed_object_mask": ExtraStream("image")}
    return out


class ObservingStudent:
    """A :class:`StudentAdapter` that filters each observation when the recorder shows it (``observe``, called by
    the extras function after every reset / step) and acts on that same filter state when ``act`` is called with
    that observation next, so the logged predictions are exactly those the student acted on."""

    def __init__(self, adapter: StudentAdapter, env: HoiEnv, reconstruction: bool = True) -> None:
        self.adapter, self.env, self.reconstruction = adapter, env, reconstruction
        self.groups, self.camera = adapter.groups, adapter.camera
        self._obs: Mapping[str, torch.Tensor] | None = None
        self._action: torch.Tensor | None = None

    def reset(self, num_envs: int, num_actions: int, device: str | torch.device) -> None:
        self.adapter.reset(num_envs, num_actions, device)
        self._obs = self._action = None

    def episode_start(self, mask: torch.Tensor) -> None:
        self.adapter.episode_start(mask)

    def executed(self, actions: torch.Tensor) -> None:
        self.adapter.executed(actions)

    @torch.no_grad()
    def observe(self, obs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Filter ``obs`` (one committed step) and return the extra streams of this frame [N, ...]."""
        self._action, self._obs = self.adapter.act(obs), obs
        filt, model, s = self.adapter.filter, self.adapter.model, self.env.sim.state
        assert filt is not None
        pred = filt.predictions
        n = s.obj_pos.shape[0]
        nan = torch.full((n,), float("nan"), device=s.obj_pos.device)
        if "obj_state" in pred:
            pos, quat = pred["obj_state"][:, :3], pred["obj_state"][:, 3:7]
            quat = quat / quat.norm(dim=-1, keepdim=True).clamp_min(1e-8)
            err = (pos - s.obj_pos).norm(dim=-1)
        else:
            pos, quat, err = torch.full_like(s.obj_pos, float("nan")), torch.full_like(s.obj_quat, float("nan")), nan
        contact = pred["contact"][:, 0] if "contact" in pred else nan
        out = {"predicted_object": torch.cat([pos, quat], -1),
               "world_model": torch.stack([err, contact, self.env.contacts.object_contact[:, 0].float()], -1)}
        if self.reconstruction:
            if model.decoder.image is None:
                raise UserError("the student's world model has no image decoder: view it without reconstructions")
            image = model.decoder.predict_image(model.rssm.features(filt.state)).clamp(0.0, 1.0)
            out |= {"reconstructed_depth": image[:, 0], "reconstructed_object_mask": image[:, 1]}
        return out

    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        if self._obs is not obs:  # not shown by the recorder first: filter it now
            self.observe(obs)
        assert self._action is not None
        return self._action


@dataclass
class StudentView:
    """A recorded student rollout, the env it ran in and the extra streams' specs."""

    record: RolloutRecord
    env: HoiEnv
    checkpoint: Path | None
    extras: dict[str, ExtraStream]


def view_env(cfg: StudentRunConfig, clips: list, *, num_envs: int, auto_reset: bool) -> HoiEnv:
    """The student's env (camera on, proprio + goal): evaluation settings, or the run's own with ``auto_reset``."""
    init = cfg.init if auto_reset else ReferenceInitConfig(mode="start", psi=1)
    term = TerminationConfig(rollout_length=cfg.episode_length) if auto_reset else TerminationConfig(rollout_length=EVAL_ROLLOUT_LENGTH)
    return student_env(cfg, num_envs=num_envs, init=init, terminations=term, clips=clips, groups=EVAL_GROUPS)


@torch.no_grad()
def view_student_policy(policy: StudentPolicy, world_model: WorldModel, cfg: StudentRunConfig, *,
                        clip_names: list[str] | None = None, steps: int | None = None, auto_reset: bool = False,
                        num_envs: int | None = None, reconstruction: bool = True,
                        checkpoint: Path | None = None) -> StudentView:
    """Roll a student (policy + world model, run config ``cfg``) out and record it with its world-model streams;
    clips and env counts as :func:`dreamwarp.viz.teacher_rollout.view_teacher`."""
    clips = student_clips(cfg)
    if auto_reset:
        chosen, n = choose_clips(clips, clip_names, None), num_envs or 1
    else:
        chosen = choose_clips(clips, clip_names, num_envs or 1)
        if clip_names and num_envs is not None and num_envs != len(chosen):
            raise UserError(f"--num-envs {num_envs} with {len(chosen)} --clip: the evaluation mode runs one env per clip "
                            "(leave --num-envs out, or use --auto-reset)")
        n = len(chosen)
    env = view_env(cfg, chosen, num_envs=n, auto_reset=auto_reset)
    cam = env.camera.cfg if env.camera is not None else None
    extras = student_extras(1.0 / cam.far_m if cam is not None else 1.0, reconstruction)
    actor = ObservingStudent(StudentAdapter(policy, world_model), env, reconstruction)
    record = record_rollout(env, actor, rollout_steps(env, steps, auto_reset), mode="auto_reset" if auto_reset else "eval",
                            extras=extras, extras_fn=lambda frame, obs, info: actor.observe(obs))
    return StudentView(record, env, checkpoint, extras)


def view_student(checkpoint: str | Path, *, device: str = "cpu", data: str | None = None, assets: str | None = None,
                 object_name: str | None = None, solver: str | None = None, **kw: Any) -> StudentView:
    """:func:`view_student_policy` of a train-student checkpoint (other clips with ``data`` / ``object_name``, another
    Newton solver with ``solver``)."""
    policy, model, cfg = load_student(checkpoint, device)
    cfg = dataclasses.replace(cfg, device=device, compile=False, data=data if data is not None else cfg.data,
                              assets=assets if assets is not None else cfg.assets,
                              object_name=object_name if object_name is not None else cfg.object_name,
                              solver=solver if solver is not None else cfg.solver)
    return view_student_policy(policy, model, cfg, checkpoint=Path(checkpoint), **kw)
