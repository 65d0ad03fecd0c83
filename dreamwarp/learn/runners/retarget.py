# SPDX-License-Identifier: MIT
"""The teacher-corrected reference ("retarget", docs/student.md#reference; InterMimic's OMOMO_retarget): a trained teacher
rolled out on every clip exactly as evaluation runs it (docs/task.md#evaluation: stateInit Start, the policy's
deterministic mean, no auto-reset; :mod:`dreamwarp.eval.evaluate`), its simulated states written back as clips
in the same ``.pt`` format ([T, 591] float32, 30 fps, :class:`dreamwarp.data.clip.HoiClip`).

Frame t of a retargeted clip is the simulator's state after t control steps (frame 0: the reset to the source
clip's frame 0, so it equals the source's state up to the fitted skeleton's FK). Columns:

* root, body and object poses: the simulator's (``SimState`` views: body origins, xyzw quaternions);
* joint rotation vectors: the simulator's hinge angles converted exactly
  (:func:`dreamwarp.assets.kinematics.rotvec_from_hinges`, angle in [0, pi]);
* contact labels (:func:`retarget_contact_labels`): per body, -1 where the source clip says -1, else 1
  where the body touches the object in the simulation and 0 where it does not; the object flag is 1 where
  the humanoid touches the object (docs/task.md#contacts). Frame 0 keeps the source's labels.

Clips the teacher completes (its run reaches the last frame, L - 1: :func:`dreamwarp.tasks.clip_metrics.clip_completed`,
the rule of evaluation's Succ, so a failure termination or NaN-guard repair at frame L - 1 itself still completes the
clip, whose last frame is then that step's state) are kept whole; with ``min_fraction`` < 1 a failed clip is kept truncated before the failing step
(frames 0 .. p - 1 for a failure at progress p) when those are at least ``min_fraction`` of the clip. Every
written clip is validated (format and plausibility) before it is kept. States are collected on the device
into preallocated buffers [T, N, ...] and copied to the host once, after the rollout.

Contact labels, against InterMimic: OMOMO_retarget keeps the source clips' labels unchanged (measured on
InterMimic's public files, docs/student.md#reference), although its states differ from the MoCap by centimetres, so a label 1
can name a hand the corrected motion holds off the object and 0 a body it rests on. Here the 1 / 0 labels
describe the corrected states themselves, read from the simulated contacts with the object only (touching
the ground stays 0, "unconstrained", as the feet are in the source). The -1 labels are a constraint, not an
observation ("must not touch"): they are kept where the source has them, also where the simulated body did
touch the object (those are counted per clip as ``forbidden_contacts``), so a student trained on the
retarget is still penalised for such touches (r_cg_all) instead of being taught them.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dreamwarp.assets.kinematics import rotvec_from_hinges
from dreamwarp.data.clip import FPS, NUM_BODIES, ClipError, HoiClip, clip_from_raw
from dreamwarp.learn.runners.reference import REPORT_NAME  # noqa: F401 - the folder's report (re-exported)
from dreamwarp.learn.runners.teacher import (
    TeacherRunConfig,
    load_teacher,
    make_env,
    select_clips,
)
from dreamwarp.models.actor_critic import ActorCritic
from dreamwarp.tasks.clip_metrics import (
    EVAL_ROLLOUT_LENGTH,
    STOP_CHECK_EVERY,
    ClipResult,
    EvalTracker,
    clip_completed,
)
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import FAILURE_REASONS, TerminationConfig

log = logging.getLogger(__name__)

NAN_REPAIRED = "nan_repaired"  # a world the simulator's NaN guard put back: a failure for the retarget
FAILURES = FAILURE_REASONS + (NAN_REPAIRED,)
# per-frame quantities recorded from the simulator: name -> trailing shape
RECORDED = {"root_pos": (3,), "root_quat": (4,), "joint_q": None, "body_pos": (NUM_BODIES, 3), "body_quat": (NUM_BODIES, 4),
            "obj_pos": (3,), "obj_quat": (4,), "body_object_contact": (NUM_BODIES,), "obj_contact": ()}


@dataclass
class ClipRecord:
    """What happened to one source clip (one entry of retarget.json)."""

    name: str
    source_frames: int  # L
    steps: int  # execution steps, as dreamwarp eval counts them
    success: bool  # completed: reached frame L - 1 (dreamwarp.tasks.clip_metrics.clip_completed, as eval's Succ)
    failure: str | None  # first failure reason (FAILURE_REASONS or "nan_repaired"), None if none; a completed clip
    # has one only when it failed at its last frame, L - 1
    failed_at: int | None  # progress of the failing step
    frames_kept: int  # frames written (0: dropped)
    kept: bool
    dropped_reason: str | None
    e_h_cm: float  # mean key-body error over steps 1 .. steps - 1 (dreamwarp eval's E_h), cm
    e_o_cm: float  # mean object-point error, same steps, cm
    forbidden_contacts: int  # kept (frame, body) pairs with source label -1 that touched the object in simulation
    contact_frames_source: int  # kept frames with a source label 1 (any body)
    contact_frames_retarget: int  # kept frames with a retargeted label 1 (any body)


@dataclass
class RetargetResult:
    """Kept clips (host, in source order) and one record per source clip."""

    clips: list[HoiClip]
    records: list[ClipRecord]
    meta: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        rs = self.records
        return {"clips": len(rs), "succeeded": sum(r.success for r in rs), "kept": sum(r.kept for r in rs),
                "frames_source": sum(r.source_frames for r in rs), "frames_kept": sum(r.frames_kept for r in rs)}

    def to_json(self) -> dict[str, Any]:
        return {**self.meta, "summary": self.summary(), "clips": [dataclasses.asdict(r) for r in self.records]}


def retarget_contact_labels(source: torch.Tensor, touches_object: torch.Tensor) -> torch.Tensor:
    """Per-body labels of a retargeted frame (see the module docstring): source [..., 52] in {-1, 0, 1},
    touches_object [..., 52] in {0, 1} (simulated contact with the object) -> [..., 52] in {-1, 0, 1}."""
    return torch.where(source < -0.5, torch.full_like(source, -1.0), (touches_object > 0.5).to(source.dtype))


class RolloutRecorder:
    """Preallocated device buffers [T, N, ...] of the simulated states per frame, and per env the first
    failure (progress and reason); nothing is read on the host until :meth:`to_host`.

    Per step: ``record(frame)`` after ``set_clips`` (frame 0) and after each ``env.step`` (frame k), then
    ``update(terminated, truncated, info)``.
    """

    def __init__(self, env: Any, frames: int) -> None:
        self.env, self.frames = env, frames
        n, dev = env.num_envs, env.device
        dofs = env.robot.num_dofs
        self.buffers = {k: torch.zeros((frames, n) + (shape if shape is not None else (dofs,)), device=dev)
                        for k, shape in RECORDED.items()}
        self.never = frames + 1  # "no failure" sentinel (larger than any progress)
        self.failed_at = torch.full((n,), self.never, dtype=torch.long, device=dev)
        self.reason = torch.full((n,), -1, dtype=torch.long, device=dev)
        self.alive = torch.ones(n, dtype=torch.bool, device=dev)

    def record(self, frame: int) -> None:
        s, c = self.env.sim.state, self.env.contacts
        now = {"root_pos": s.root_pos, "root_quat": s.root_quat, "joint_q": s.joint_q, "body_pos": s.body_pos,
               "body_quat": s.body_quat, "obj_pos": s.obj_pos, "obj_quat": s.obj_quat,
               "body_object_contact": c.body_contact_object, "obj_contact": c.object_contact[:, 0]}
        for k, buf in self.buffers.items():
            buf[frame].copy_(now[k])

    def update(self, terminated: torch.Tensor, truncated: torch.Tensor, info: dict[str, Any]) -> None:
        reasons = [info["termination_reasons"][k] for k in FAILURE_REASONS]
        repaired = info.get("nan_repaired", torch.zeros_like(terminated))
        failed = torch.stack(reasons + [repaired])  # [R, N]
        new = self.alive & failed.any(dim=0)
        self.failed_at = torch.where(new, info["progress"], self.failed_at)
        self.reason = torch.where(new, failed.float().argmax(dim=0), self.reason)  # first reason that holds
        self.alive = self.alive & ~(terminated | truncated | repaired)

    def to_host(self) -> dict[str, torch.Tensor]:
        """Every buffer [T, N, ...] and ``failed_at`` / ``reason`` [N] on the CPU (one copy each)."""
        out = {k: v.cpu() for k, v in self.buffers.items()}
        out["failed_at"], out["reason"] = self.failed_at.cpu(), self.reason.cpu()
        return out


def _retarget_clip(src: HoiClip, rec: dict[str, torch.Tensor], i: int, frames: int) -> HoiClip:
    """Env ``i``'s first ``frames`` recorded frames as a clip named like ``src`` (validated)."""
    sl = slice(0, frames)
    contact = retarget_contact_labels(src.contact[sl].cpu(), rec["body_object_contact"][sl, i])
    contact[0] = src.contact[0].cpu()  # frame 0 is the reset to the source's state: no simulated contact yet
    obj_contact = (rec["obj_contact"][sl, i] > 0.5).float()
    obj_contact[0] = src.obj_contact[0].cpu()
    clip = HoiClip(
        name=src.name, subject=src.subject, object_name=src.object_name,
        root_pos=rec["root_pos"][sl, i], root_quat=rec["root_quat"][sl, i], dof_rotvec=rotvec_from_hinges(rec["joint_q"][sl, i]),
        body_pos=rec["body_pos"][sl, i], body_quat=rec["body_quat"][sl, i], obj_pos=rec["obj_pos"][sl, i],
        obj_quat=rec["obj_quat"][sl, i], obj_contact=obj_contact, contact=contact, fps=FPS,
    )
    return clip_from_raw(clip.to_tensor(), src.name, subject=src.subject, object_name=src.object_name)


def _keep_or_drop(src: HoiClip, res: ClipResult, rec: dict[str, torch.Tensor], i: int,
                  min_fraction: float) -> tuple[HoiClip | None, ClipRecord]:
    """The retargeted clip of env ``i`` (None: dropped) and its record."""
    length = src.num_frames
    failed_at = int(rec["failed_at"][i])
    failed = failed_at <= length  # else the "never failed" sentinel
    success = clip_completed(res.steps, length)  # eval's Succ: the run reached frame L - 1 (also when it failed there)
    frames = length if success else failed_at  # a failure at progress p < L - 1 keeps frames 0 .. p - 1
    clip, dropped = None, None
    if frames < 2:
        dropped = f"failed at frame {failed_at} of {length}: fewer than 2 frames before the failure"
    elif frames < min_fraction * length - 1e-9:
        dropped = f"failed at frame {failed_at} of {length}: {frames / length:.2f} of the clip before it, below min_fraction {min_fraction:g}"
    else:
        try:
            clip = _retarget_clip(src, rec, i, frames)
        except ClipError as e:  # e.g. physically implausible states: never written
            dropped = f"invalid: {e}"
            log.warning("retarget: %s dropped: %s", src.name, e)
    n = frames if clip is not None else 0
    src_c, touch = src.contact[:n].cpu(), rec["body_object_contact"][:n, i]
    record = ClipRecord(
        name=src.name, source_frames=length, steps=res.steps, success=success,
        failure=FAILURES[int(rec["reason"][i])] if failed else None, failed_at=failed_at if failed else None,
        frames_kept=n, kept=clip is not None, dropped_reason=dropped,
        e_h_cm=_finite(res.human_error_cm), e_o_cm=_finite(res.object_error_cm),
        forbidden_contacts=int(((src_c[1:] < -0.5) & (touch[1:] > 0.5)).sum()),
        contact_frames_source=int((src_c > 0.5).any(-1).sum()),
        contact_frames_retarget=int((clip.contact > 0.5).any(-1).sum()) if clip is not None else 0,
    )
    return clip, record


@torch.no_grad()
def retarget_policy(policy: ActorCritic, cfg: TeacherRunConfig, *, min_fraction: float = 1.0) -> RetargetResult:
    """Roll ``policy`` out once on every clip of ``cfg``'s data (whole clips) and keep the completed ones
    (or, with ``min_fraction`` < 1, failed ones truncated before the failure when they keep at least that
    fraction of their frames). See the module docstring."""
    if not 0.0 < min_fraction <= 1.0:
        raise ValueError(f"min_fraction must be in (0, 1], got {min_fraction}")
    cfg = dataclasses.replace(cfg, segments="whole")  # the retarget replaces whole clips, named as the sources
    clips = select_clips(cfg)
    m = len(clips)
    longest = max(c.num_frames for c in clips)
    init = ReferenceInitConfig(mode="start", psi=1)  # F: stateInit Start, no PSI (as evaluate_policy)
    # evaluation's rollout cap, raised for a clip longer than it so that every clip can reach its end
    term = TerminationConfig(rollout_length=max(EVAL_ROLLOUT_LENGTH, longest + 1))
    env = make_env(cfg, num_envs=m, init=init, terminations=term, clips=clips)
    if env.robot.num_bodies != NUM_BODIES:
        raise ValueError(f"robot {env.robot.name!r} has {env.robot.num_bodies} bodies; the clip format holds {NUM_BODIES}")
    dev = env.device
    clip_ids = torch.arange(m, device=dev)
    tracker = EvalTracker(m, env.motion.lengths, dev)
    recorder = RolloutRecorder(env, longest)
    obs = env.set_clips(clip_ids)
    tracker.begin(torch.ones(m, dtype=torch.bool, device=dev), clip_ids)
    recorder.record(0)
    for frame in range(1, longest):
        act = policy.act(obs["teacher"], deterministic=True).mu
        obs, _, terminated, truncated, info = env.step(act, auto_reset=False)
        recorder.record(frame)
        alive = recorder.alive
        tracker.record(torch.where(alive, info["progress"], torch.zeros_like(info["progress"])), info["key_body_error"], info["object_error"])
        recorder.update(terminated, truncated, info)
        tracker.end(alive & ~recorder.alive)
        if frame % STOP_CHECK_EVERY == 0 and not bool(recorder.alive.any()):  # an occasional host check to stop early
            break
    tracker.end(recorder.alive)
    results = tracker.results(env.motion.names, [env.object_name] * m)
    rec = recorder.to_host()
    kept: list[HoiClip] = []
    records: list[ClipRecord] = []
    for i, (src, res) in enumerate(zip(clips, results, strict=True)):
        clip, record = _keep_or_drop(src, res, rec, i, min_fraction)
        records.append(record)
        if clip is not None:
            kept.append(clip)
    meta = {"object": env.object_name, "min_fraction": min_fraction, "fps": FPS,
            "contact_rule": "label -1 where the source is -1, else 1 where the body touches the object in simulation, 0 "
                            "otherwise; object flag: the humanoid touches the object; frame 0: the source's labels"}
    return RetargetResult(kept, records, meta)


def _finite(x: float) -> float | None:
    return None if math.isnan(x) else round(x, 4)


def retarget_checkpoint(path: str | Path, *, data: str | None = None, assets: str | None = None, object_name: str | None = None,
                        device: str = "cpu", min_fraction: float = 1.0) -> RetargetResult:
    """Load a teacher checkpoint and retarget ``data`` (default: the data it was trained on) with it."""
    policy, cfg = load_teacher(path, device)
    cfg = dataclasses.replace(cfg, device=device, data=data if data is not None else cfg.data,
                              assets=assets if assets is not None else cfg.assets,
                              object_name=object_name if object_name is not None else cfg.object_name)
    result = retarget_policy(policy, cfg, min_fraction=min_fraction)
    result.meta = {"checkpoint": str(Path(path).resolve()), "data": cfg.data, "assets": cfg.assets, "device": device, **result.meta}
    return result


def write_retarget(result: RetargetResult, out: str | Path) -> Path:
    """Write the kept clips as ``<name>.pt`` and ``retarget.json`` into the folder ``out`` (created)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for clip in result.clips:
        clip.save(out / f"{clip.name}.pt")
    (out / REPORT_NAME).write_text(json.dumps(result.to_json(), indent=2) + "\n")
    return out
