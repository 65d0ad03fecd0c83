# SPDX-License-Identifier: MIT
"""Rolling a policy out on HoiEnv and keeping, on the device, what a viewer shows of it.

:func:`record_rollout` steps an env with a policy's actions for T control steps and fills preallocated
device buffers [T + 1, N, ...] (frame 0: the state after the reset, frame k: after step k); nothing is
read on the host inside the loop except, in the evaluation mode, one "has every env ended?" check every
``stop_check_every`` steps. :meth:`RolloutBuffers.to_host` copies each buffer to the host once.

Modes:

* ``"eval"``: as ``dreamwarp eval`` runs a clip (docs/task.md#evaluation): each env starts on its clip's
  first frame (``env.set_clips``), no auto-reset; an env's rows end at its first termination or timeout
  (``RolloutRecord.last_frame``), the rollout stops when every env has ended.
* ``"auto_reset"``: ``env.reset()`` (the env's RSI), then T steps with auto-reset. The state of a frame
  at which an env ended is the new episode's first state (the terminal state is replaced by the reset,
  as the policy sees it); that frame's reward, errors and termination reasons are the ended episode's
  last step.

Per frame (all [T + 1, N, ...]): simulated body poses, per-body contact with the object, object pose and
its humanoid-contact flag; the reference frame the env tracks (``env.clip``, ``env.progress``): body and
object poses, contact labels; the interaction graph (the object point nearest to each body, from the
env's :class:`~dreamwarp.kernels.interaction_graph.InteractionGraph`); the camera's ``image`` group
(depth, object mask) and segmentation ids when the env has a camera. Per step (rows 1..T; row 0 is NaN
or False): reward, its terms (``info["reward_terms"]``), key-body and object errors (m), terminated,
truncated, the termination reasons (``info["termination_reasons"]``, plus ``nan_repaired`` where the
simulator's NaN guard runs), episode length and return.

Extra streams (a student's world-model reconstructions, its predicted object pose, ...): declare them
as :class:`ExtraStream` s and pass ``extras_fn(frame, obs, info)`` returning name -> tensor [N, ...] for
every frame (``info`` is None at frame 0); they are buffered as the rest and logged by
:func:`dreamwarp.viz.rollout_view.log_rollout`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from dreamwarp.assets.robot import RobotSpec

MODES = ("eval", "auto_reset")
EXTRA_KINDS = ("depth", "image", "segmentation", "object_pose", "scalars")
EXTRA_SHAPES = {"depth": "[H, W] in units where `meter` units = 1 m", "image": "[H, W] grey in [0, 1] or [H, W, 3] RGB",
                "segmentation": "[H, W] class ids", "object_pose": "[7]: position xyz, quaternion xyzw",
                "scalars": "[K] series (K = len(names))"}
STOP_CHECK_EVERY = 16  # control steps between the eval mode's host checks (as retarget and evaluate_policy)
NAN_REPAIRED = "nan_repaired"

Actor = Callable[[dict[str, torch.Tensor]], torch.Tensor]  # obs -> actions [N, A]
ExtrasFn = Callable[[int, dict[str, torch.Tensor], "dict[str, Any] | None"], Mapping[str, torch.Tensor]]


@dataclass(frozen=True)
class ExtraStream:
    """A per-frame stream the env does not produce; ``kind`` in :data:`EXTRA_KINDS`, per-env shapes in
    :data:`EXTRA_SHAPES`. ``names``: series names of ``scalars``; ``meter``: depth units per metre;
    ``class_names``: labels of segmentation ids."""

    kind: str
    names: tuple[str, ...] = ()
    meter: float = 1.0
    class_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in EXTRA_KINDS:
            raise ValueError(f"ExtraStream kind must be one of {EXTRA_KINDS}, got {self.kind!r}")


@dataclass
class RolloutRecord:
    """A recorded rollout on the host (numpy); shapes [F, N, ...] with F = frames (T + 1) unless noted."""

    mode: str
    fps: float
    clip_names: list[str]  # the env's clips (``clip`` indexes them)
    object_name: str
    state: dict[str, np.ndarray]  # per frame: body_pos, body_quat, body_contact, obj_pos, obj_quat, obj_contact,
    # ref_body_pos, ref_body_quat, ref_contact, ref_obj_pos, ref_obj_quat, ref_obj_contact, ig_point, clip, clip_frame
    step: dict[str, np.ndarray]  # per step (row 0 unused): reward, key_body_error, object_error, terminated,
    # truncated, episode_length, episode_return, reward_terms [F, N, K], reasons [F, N, R]
    term_names: list[str]
    reason_names: list[str]
    last_frame: np.ndarray  # [N] last frame logged per env (eval mode: its first end; else F - 1)
    image: np.ndarray | None = None  # [F, N, 2, H, W] the camera's image group (depth, object mask)
    segmentation: np.ndarray | None = None  # [F, N, H, W] segmentation ids
    depth_meter: float = 1.0  # depth units per metre of image[:, :, 0]
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # name -> [F, N, ...]
    simulation: dict[str, Any] = field(default_factory=dict)  # the env's physics: solver, control_dt, substeps
    robot: RobotSpec | None = None  # the humanoid's robot (env.robot; None: the default robot, SMPL-X)

    @property
    def frames(self) -> int:
        return int(self.state["body_pos"].shape[0])

    @property
    def num_envs(self) -> int:
        return int(self.state["body_pos"].shape[1])

    @property
    def done(self) -> np.ndarray:
        """[F, N] bool: the episode of that env ended at that step (terminated or truncated), within its logged rows."""
        d = self.step["terminated"] | self.step["truncated"]
        d[0] = False
        return d & (np.arange(self.frames)[:, None] <= self.last_frame[None, :])


class RolloutBuffers:
    """Preallocated device buffers for ``frames`` frames of ``env`` (a HoiEnv); see the module docstring."""

    def __init__(self, env: Any, frames: int, *, extras: Mapping[str, ExtraStream] | None = None) -> None:
        if frames < 1:
            raise ValueError(f"RolloutBuffers: frames must be >= 1, got {frames}")
        self.env, self.frames = env, frames
        n, dev, b = env.num_envs, env.device, env.robot.num_bodies
        self.extras_spec = dict(extras or {})

        def z(*shape: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros((frames, n) + shape, dtype=dtype, device=dev)

        self.state = {"body_pos": z(b, 3), "body_quat": z(b, 4), "body_contact": z(b), "obj_pos": z(3), "obj_quat": z(4),
                      "obj_contact": z(), "ref_body_pos": z(b, 3), "ref_body_quat": z(b, 4), "ref_contact": z(b),
                      "ref_obj_pos": z(3), "ref_obj_quat": z(4), "ref_obj_contact": z(), "ig_point": z(b, 3),
                      "clip": z(dtype=torch.long), "clip_frame": z(dtype=torch.long)}
        nan = float("nan")
        self.step = {k: z().fill_(nan) for k in ("reward", "key_body_error", "object_error", "episode_return")}
        self.step["episode_length"] = z(dtype=torch.long)
        self.step["terminated"], self.step["truncated"] = z(dtype=torch.bool), z(dtype=torch.bool)
        self.term_names: list[str] | None = None  # known at the first step
        self.reason_names: list[str] | None = None
        self.camera = getattr(env, "camera", None)
        self.image = self.segmentation = None
        if self.camera is not None:
            self.image = z(*self.camera.image.shape[1:])
            self.segmentation = z(*self.camera.seg.shape[1:], dtype=torch.int32)
        self.extras: dict[str, torch.Tensor] = {}
        self.last_frame = torch.full((n,), frames - 1, dtype=torch.long, device=dev)
        self.alive = torch.ones(n, dtype=torch.bool, device=dev)

    def record_state(self, frame: int, obs: Mapping[str, torch.Tensor]) -> None:
        """The simulated state, the reference it tracks, the IG and the images at ``frame`` (after the reset / step)."""
        env, s, c = self.env, self.env.sim.state, self.env.contacts
        ref = env.motion.reference(env.clip, env.progress, (0,))
        ig_world, _ = env.ig_sim.nearest(s.body_pos, s.root_quat, s.obj_pos, s.obj_quat)  # body - nearest point
        now = {"body_pos": s.body_pos, "body_quat": s.body_quat, "body_contact": c.body_contact_object, "obj_pos": s.obj_pos,
               "obj_quat": s.obj_quat, "obj_contact": c.object_contact[:, 0], "ref_body_pos": ref.body_pos[:, 0],
               "ref_body_quat": ref.body_quat[:, 0], "ref_contact": ref.contact[:, 0], "ref_obj_pos": ref.obj_pos[:, 0],
               "ref_obj_quat": ref.obj_quat[:, 0], "ref_obj_contact": ref.obj_contact[:, 0], "ig_point": s.body_pos - ig_world,
               "clip": env.clip, "clip_frame": ref.frame[:, 0]}
        for k, buf in self.state.items():
            buf[frame].copy_(now[k])
        if self.image is not None:
            self.image[frame].copy_(obs["image"])
            self.segmentation[frame].copy_(self.camera.seg)

    def record_step(self, frame: int, reward: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                    info: Mapping[str, Any]) -> None:
        """Reward, terms, errors and episode ends of the step that led to ``frame`` (>= 1)."""
        terms, reasons = dict(info["reward_terms"]), dict(info["termination_reasons"])
        if "nan_repaired" in info:
            reasons[NAN_REPAIRED] = info["nan_repaired"]
        if self.term_names is None:
            self.term_names, self.reason_names = list(terms), list(reasons)
            n, dev = self.env.num_envs, self.env.device
            self.step["reward_terms"] = torch.full((self.frames, n, len(terms)), float("nan"), device=dev)
            self.step["reasons"] = torch.zeros((self.frames, n, len(reasons)), dtype=torch.bool, device=dev)
        elif list(terms) != self.term_names or list(reasons) != self.reason_names:
            raise ValueError(f"step {frame}: reward terms / termination reasons changed: {list(terms)}, {list(reasons)}")
        st = self.step
        st["reward"][frame].copy_(reward)
        st["key_body_error"][frame].copy_(info["key_body_error"])
        st["object_error"][frame].copy_(info["object_error"])
        st["terminated"][frame].copy_(terminated)
        st["truncated"][frame].copy_(truncated)
        st["episode_length"][frame].copy_(info["episode_length"])
        st["episode_return"][frame].copy_(info["episode_return"])
        st["reward_terms"][frame].copy_(torch.stack([terms[k] for k in self.term_names], dim=-1))
        st["reasons"][frame].copy_(torch.stack([reasons[k] for k in self.reason_names], dim=-1))

    def end_episodes(self, frame: int, done: torch.Tensor) -> torch.Tensor:
        """Eval mode: envs whose first end is at ``frame`` stop being logged after it; returns the alive mask [N]."""
        new = self.alive & done
        self.last_frame = torch.where(new, torch.full_like(self.last_frame, frame), self.last_frame)
        self.alive = self.alive & ~done
        return self.alive

    def record_extras(self, frame: int, values: Mapping[str, torch.Tensor]) -> None:
        """Declared extra streams at ``frame``: name -> [N, ...] (every declared name, every frame)."""
        missing, unknown = set(self.extras_spec) - set(values), set(values) - set(self.extras_spec)
        if missing or unknown:
            raise ValueError(f"frame {frame}: extras_fn must return exactly the declared streams {sorted(self.extras_spec)}; "
                             f"missing {sorted(missing)}, undeclared {sorted(unknown)}")
        for name, v in values.items():
            buf = self.extras.get(name)
            if buf is None:
                buf = self.extras[name] = torch.zeros((self.frames,) + tuple(v.shape), dtype=v.dtype, device=v.device)
            if tuple(v.shape) != tuple(buf.shape[1:]):
                raise ValueError(f"frame {frame}: extra stream {name!r} has shape {tuple(v.shape)}, earlier {tuple(buf.shape[1:])}")
            buf[frame].copy_(v)

    def to_host(self, frames_used: int, *, mode: str) -> RolloutRecord:
        """Frames 0 .. frames_used - 1 of every buffer on the host (one copy each)."""
        if not 1 <= frames_used <= self.frames:
            raise ValueError(f"frames_used must be in [1, {self.frames}], got {frames_used}")
        host = lambda t: t[:frames_used].cpu().numpy()
        env = self.env
        step = {k: host(v) for k, v in self.step.items()}
        if self.term_names is None:  # no step was taken
            n = env.num_envs
            step["reward_terms"], step["reasons"] = np.zeros((frames_used, n, 0), np.float32), np.zeros((frames_used, n, 0), bool)
        cam_cfg = getattr(getattr(env, "camera", None), "cfg", None)
        return RolloutRecord(
            mode=mode, fps=1.0 / env.cfg.sim.control_dt, clip_names=list(env.motion.names), object_name=env.object_name,
            state={k: host(v) for k, v in self.state.items()}, step=step, term_names=list(self.term_names or []),
            reason_names=list(self.reason_names or []), last_frame=np.minimum(self.last_frame.cpu().numpy(), frames_used - 1),
            image=None if self.image is None else host(self.image),
            segmentation=None if self.segmentation is None else host(self.segmentation),
            depth_meter=1.0 if cam_cfg is None else 1.0 / cam_cfg.far_m,  # depth = min(z, far) / far (G.5)
            extras={k: host(v) for k, v in self.extras.items()},
            simulation={"solver": env.cfg.sim.solver, "control_dt": env.cfg.sim.control_dt, "substeps": env.cfg.sim.substeps},
            robot=env.robot)


@torch.no_grad()
def record_rollout(env: Any, act: Actor | Any, steps: int, *, mode: str = "eval", clip_ids: torch.Tensor | Sequence[int] | None = None,
                   extras: Mapping[str, ExtraStream] | None = None, extras_fn: ExtrasFn | None = None,
                   stop_check_every: int = STOP_CHECK_EVERY) -> RolloutRecord:
    """Roll a policy out on ``env`` for up to ``steps`` control steps (see the module docstring for the modes);
    ``clip_ids`` [N]: each env's clip in the eval mode (default 0, 1, ..., N - 1).

    ``act`` is ``act(obs) -> actions [N, A]``, or a policy adapter (an object with ``act(obs)``, ``reset(num_envs,
    num_actions, device)`` and ``episode_start(mask [N])``, as :mod:`dreamwarp.eval.policy_adapter` defines them):
    it is reset before the first step and told which envs start a new episode after each auto-reset."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if (extras_fn is None) != (not extras):
        raise ValueError("record_rollout: give extras (the streams' specs) and extras_fn (their values) together")
    n = env.num_envs
    if mode == "eval":
        ids = torch.arange(n) if clip_ids is None else torch.as_tensor(clip_ids, dtype=torch.long)
        if ids.shape != (n,):
            raise ValueError(f"clip_ids must be [{n}] (one clip per env), got {tuple(ids.shape)}")
        if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= env.motion.num_clips):
            raise ValueError(f"clip_ids must lie in [0, {env.motion.num_clips}), got {ids.tolist()}")
        obs = env.set_clips(ids.to(env.device))
    else:
        obs = env.reset()
    adapter = act if hasattr(act, "act") else None
    if adapter is not None:
        adapter.reset(n, env.num_actions, env.device)
    policy = adapter.act if adapter is not None else act
    buf = RolloutBuffers(env, steps + 1, extras=extras)
    buf.record_state(0, obs)
    if extras_fn is not None:
        buf.record_extras(0, extras_fn(0, obs, None))
    used = steps + 1
    for k in range(1, steps + 1):
        obs, reward, term, trunc, info = env.step(policy(obs), auto_reset=mode == "auto_reset")
        if adapter is not None and mode == "auto_reset":
            adapter.episode_start(term | trunc)  # a recurrent policy (a student's filter) restarts the reset envs
        buf.record_step(k, reward, term, trunc, info)
        buf.record_state(k, obs)
        if extras_fn is not None:
            buf.record_extras(k, extras_fn(k, obs, info))
        if mode == "eval":
            alive = buf.end_episodes(k, term | trunc)
            if k % stop_check_every == 0 and not bool(alive.any()):  # an occasional host check to stop early
                used = k + 1
                break
    if mode == "eval":  # the rows up to the last env's end (the loop checks only every stop_check_every steps)
        used = min(used, int(buf.last_frame.max()) + 1)
    return buf.to_host(used, mode=mode)
