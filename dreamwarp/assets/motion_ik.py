# SPDX-License-Identifier: MIT
"""Kinematic retargeting of a clip onto a URDF robot (the G1): key-body targets with the robot's bone lengths,
then inverse kinematics of every frame at once (the G1's PD replay).

Neither InterMimic nor DreamMimic retargets OMOMO to G1 joint angles (docs/sources.md#g1: the G1 tracks the SMPL-X
key bodies directly), so this is our own, in two steps:

1. **Targets** [T, K, 3] for the robot's K key bodies (:attr:`RobotSpec.key_body_ids`, each following the clip
   body :attr:`UrdfRobotSpec.clip_body_ids` names). They are built down the key-body tree (each key body's parent
   is its nearest key ancestor in the robot, else the root): a *limb* segment keeps the human segment's direction
   and the robot's length (the robot's zero-pose distance), so a knee bends as the human's does on the robot's
   thigh; a *trunk* segment (its parent the root or a link of ``trunk_links``: hips, torso, head sensor,
   shoulders) is the robot's zero-pose offset turned by the human parent body's rotation (body frames of both
   skeletons are the world frame in their zero pose, so this is the offset the human's pose implies). The root
   target is the clip's root with xy x ``reference_xy_scale`` (the env's G1 reference, so the object keeps its
   place relative to the root) and z x ``root_height_scale`` (the robot's standing root height over the human's
   first-frame root height, unless given).
2. **IK** of root position, root rotation (a rotation vector on top of the clip's root rotation) and the D hinge
   angles of all T frames at once with Adam: squared key-body position error (finger tips weighted
   ``fingertip_weight``), root rotation held near the clip's, the lower ankle at its standing height and neither
   below it (feet on the ground), second differences (smoothness) and a small pull to ``init_dof``; hinge angles
   are projected into the URDF limits after every step.

:class:`TreeFK` is the robot's forward kinematics in torch (its tests compare it with :func:`dreamwarp.assets.g1.
link_transforms` and with Newton's FK in the simulator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from dreamwarp.assets.g1 import (
    UrdfRobotSpec,
    link_transforms,
    parse_mjcf,
    parse_urdf,
    rpy_matrix,
)
from dreamwarp.rotations import (
    quat_apply,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    quat_to_matrix,
)


@dataclass(frozen=True)
class MotionIKConfig:
    """Retargeting weights and optimiser settings (ours; the sources retarget nothing, see the module docstring)."""

    iterations: int = 400  # Adam steps over all frames
    lr: float = 0.03
    fingertip_weight: float = 0.3  # the tips follow the human's fingers loosely (three-finger hand vs five)
    root_rotation_weight: float = 0.05  # per rad^2 of the root's deviation from the clip's root rotation
    ground_weight: float = 10.0  # lower ankle at its standing height; no ankle below it
    smooth_weight: float = 0.5  # squared second differences of root position and hinge angles (per frame^2)
    pose_weight: float = 1e-3  # pull of the hinges to init_dof (rad^2)
    root_height_scale: float | None = None  # None: robot standing root height / the clip's first root height
    trunk_links: tuple[str, ...] = ("pelvis", "torso_link")  # children of these keep the robot's rigid offset
    fingertip_marker: str = "_tip"  # key links whose name holds this are finger tips


@dataclass
class RetargetedMotion:
    """A clip as robot motion: root pose, hinge angles and the key-body fit; tensors [T, ...] float32."""

    name: str
    root_pos: torch.Tensor  # [T, 3]
    root_quat: torch.Tensor  # [T, 4] xyzw
    joint_q: torch.Tensor  # [T, D] rad, inside the URDF limits
    targets: torch.Tensor  # [T, K, 3] the key-body targets (step 1)
    key_pos: torch.Tensor  # [T, K, 3] the key bodies of the solution
    fps: float = 30.0
    info: dict = field(default_factory=dict)  # fit figures (cm), iterations

    def velocities(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Finite-difference root linear [T, 3], root angular (world) [T, 3] and hinge [T, D] velocities (the
        forward difference, the last frame repeats the one before)."""
        from dreamwarp.rotations import quat_conjugate, quat_to_rotvec

        dt = 1.0 / self.fps
        if self.root_pos.shape[0] < 2:
            z = torch.zeros_like(self.root_pos)
            return z, z.clone(), torch.zeros_like(self.joint_q)
        lin = (self.root_pos[1:] - self.root_pos[:-1]) / dt
        ang = quat_to_rotvec(quat_mul(self.root_quat[1:], quat_conjugate(self.root_quat[:-1]))) / dt
        qd = (self.joint_q[1:] - self.joint_q[:-1]) / dt
        return tuple(torch.cat([v, v[-1:]], dim=0) for v in (lin, ang, qd))  # type: ignore[return-value]


def _axis_angle_matrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues: unit axis [3], angles [T] -> [T, 3, 3]."""
    k = torch.zeros(3, 3, dtype=axis.dtype, device=axis.device)
    k[0, 1], k[0, 2], k[1, 0], k[1, 2], k[2, 0], k[2, 1] = -axis[2], axis[1], axis[2], -axis[0], -axis[1], axis[0]
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device)
    return eye + s * k + (1.0 - c) * (k @ k)


class TreeFK:
    """Forward kinematics of a :class:`UrdfRobotSpec`'s body tree in torch (differentiable).

    Bodies are in the spec's order (Newton's: links[0] the root); ``__call__`` maps root position [T, 3], root
    rotation [T, 4] xyzw and hinge angles [T, D] (the spec's DoF order) to world positions [T, B, 3] and rotation
    matrices [T, B, 3, 3] of every body origin.
    """

    def __init__(self, spec: UrdfRobotSpec, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32):
        path = spec.urdf
        self.links, self.joints = parse_mjcf(path) if path.endswith(".xml") else parse_urdf(path)
        names = [link.name for link in self.links]
        if tuple(names) != tuple(b.name for b in spec.bodies):
            raise ValueError(f"{path}: its links do not match the spec's bodies (the spec was built from another file)")
        self.names = tuple(names)
        idx = {n: i for i, n in enumerate(names)}
        dof_of = {j: d for d, j in enumerate(spec.dof_joint_names)}
        self.parent = [idx[j.parent] for j in self.joints]  # joints[i] moves body i + 1
        self.dof = [dof_of.get(j.name, -1) if j.kind == "revolute" else -1 for j in self.joints]
        self.origin_rot = torch.tensor(np.stack([rpy_matrix(j.rpy) for j in self.joints]), dtype=dtype, device=device)
        self.origin_pos = torch.tensor([j.xyz for j in self.joints], dtype=dtype, device=device)
        axes = np.array([j.axis if j.kind == "revolute" else (0.0, 0.0, 1.0) for j in self.joints], dtype=np.float64)
        axes /= np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12)
        self.axis = torch.tensor(axes, dtype=dtype, device=device)
        self.num_dofs = spec.num_dofs

    def __call__(self, root_pos: torch.Tensor, root_quat: torch.Tensor, joint_q: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        if joint_q.shape[-1] != self.num_dofs:
            raise ValueError(f"joint_q has {joint_q.shape[-1]} columns, the robot {self.num_dofs} DoFs")
        rots = [quat_to_matrix(quat_normalize(root_quat))]
        pos = [root_pos]
        for i, (p, d) in enumerate(zip(self.parent, self.dof, strict=True)):
            r = rots[p] @ self.origin_rot[i]
            x = pos[p] + (rots[p] @ self.origin_pos[i][:, None])[..., 0]
            if d >= 0:
                r = r @ _axis_angle_matrix(self.axis[i], joint_q[:, d])
            rots.append(r)
            pos.append(x)
        return torch.stack(pos, dim=1), torch.stack(rots, dim=1)

    def zero_pose_positions(self, joint_q: dict[str, float] | None = None) -> np.ndarray:
        """Body origins [B, 3] with the root at the origin, unrotated (numpy, float64)."""
        t = link_transforms(self.links, self.joints, joint_q or {})
        return np.stack([t[n][:3, 3] for n in self.names])


def key_tree(spec: UrdfRobotSpec) -> list[int]:
    """For each key body (index into ``spec.key_body_ids``) the index of its nearest key ancestor, -1 = the root."""
    key = list(spec.key_body_ids)
    parent = spec.parents
    out = []
    for b in key:
        a = parent[b]
        while a > 0 and a not in key:
            a = parent[a]
        out.append(key.index(a) if a in key else -1)
    return out


def key_targets(spec: UrdfRobotSpec, fk: TreeFK, clip, cfg: MotionIKConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 1 of the module docstring: root position targets [T, 3] and key-body targets [T, K, 3] of a clip."""
    dev, dt = clip.root_pos.device, torch.float32
    zero = torch.tensor(fk.zero_pose_positions(), dtype=dt, device=dev)  # [B, 3]
    s = spec.reference_xy_scale
    hz = cfg.root_height_scale
    if hz is None:
        hz = spec.init_root_height / max(float(clip.root_pos[0, 2]), 1e-3)
    root = clip.root_pos * torch.tensor([s, s, hz], dtype=dt, device=dev)
    key = list(spec.key_body_ids)
    tree = key_tree(spec)
    trunk = {i for i, b in enumerate(spec.bodies) if b.name in cfg.trunk_links} | {0}
    clip_ids = spec.clip_body_ids
    out: list[torch.Tensor] = []
    for k, (b, pk) in enumerate(zip(key, tree, strict=True)):
        pb = key[pk] if pk >= 0 else 0
        base = out[pk] if pk >= 0 else root
        if pb in trunk or pk < 0:  # the robot's rigid zero-pose offset, turned as the human parent body is
            q_h = clip.body_quat[:, clip_ids[pb]]
            out.append(base + quat_apply(q_h, (zero[b] - zero[pb]).expand_as(base)))
        else:  # a limb: the human segment's direction, the robot's length
            seg = clip.body_pos[:, clip_ids[b]] - clip.body_pos[:, clip_ids[pb]]
            length = (zero[b] - zero[pb]).norm()
            out.append(base + length * seg / seg.norm(dim=-1, keepdim=True).clamp_min(1e-6))
    return root, torch.stack(out, dim=1)


def retarget_clip(spec: UrdfRobotSpec, clip, cfg: MotionIKConfig | None = None, fk: TreeFK | None = None,
                  log_every: int = 0) -> RetargetedMotion:
    """Retarget one clip (module docstring, steps 1 and 2); runs on the clip's device."""
    return retarget_clips(spec, [clip], cfg, fk, log_every)[0]


def retarget_clips(spec: UrdfRobotSpec, clips, cfg: MotionIKConfig | None = None, fk: TreeFK | None = None,
                   log_every: int = 0) -> list[RetargetedMotion]:
    """Retarget several clips (of one device) in one IK solve: their frames are concatenated (one FK batch per
    step, so K clips cost about as much as one long clip) and the smoothness term does not cross from one clip
    into the next; each motion's ``info`` holds its own fit figures."""
    cfg = cfg or MotionIKConfig()
    if not clips:
        raise ValueError("retarget_clips needs at least one clip")
    fk = fk or TreeFK(spec, clips[0].root_pos.device)
    parts = [key_targets(spec, fk, c, cfg) for c in clips]
    lengths = [c.num_frames for c in clips]
    root_t = torch.cat([p[0] for p in parts])
    targets = torch.cat([p[1] for p in parts])
    root_q = torch.cat([c.root_quat for c in clips])
    first = torch.zeros(root_t.shape[0], dtype=torch.bool, device=root_t.device)
    first[torch.tensor([0, *np.cumsum(lengths)[:-1].tolist()], device=root_t.device)] = True
    root_pos, root_quat, q, kp, info = solve_ik(spec, fk, root_t, root_q, targets, cfg, log_every, segment_start=first)
    out, a = [], 0
    for c, n in zip(clips, lengths, strict=True):
        sl = slice(a, a + n)
        out.append(RetargetedMotion(c.name, root_pos[sl].clone(), root_quat[sl].clone(), q[sl].clone(), targets[sl].clone(),
                                    kp[sl].clone(), fps=float(c.fps), info=_fit_info(spec, kp[sl], targets[sl], info)))
        a += n
    return out


def _fit_info(spec: UrdfRobotSpec, kp: torch.Tensor, targets: torch.Tensor, shared: dict) -> dict:
    """Fit figures (cm) of key bodies [T, K, 3] against their targets, with the solve's shared entries."""
    names = [spec.bodies[b].name for b in spec.key_body_ids]
    err = (kp - targets).norm(dim=-1)
    out = {**shared, "fit_cm": 100.0 * float(err.mean()), "fit_max_cm": 100.0 * float(err.max()),
           "fit_cm_per_body": {n: round(100.0 * float(e), 2) for n, e in zip(names, err.mean(0), strict=True)}}
    feet = [list(spec.key_body_ids).index(f) for f in spec.foot_body_ids if f in spec.key_body_ids]
    if feet:  # the feet are key bodies (both G1s): this motion's own lowest ankle
        out["min_ankle_z_m"] = float(kp[:, feet, 2].min())
    return out


def solve_ik(spec: UrdfRobotSpec, fk: TreeFK, root_target: torch.Tensor, root_quat_ref: torch.Tensor, targets: torch.Tensor,
             cfg: MotionIKConfig, log_every: int = 0, segment_start: torch.Tensor | None = None
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
    """Step 2: root position [T, 3] (starting at ``root_target``), root rotation [T, 4] (near ``root_quat_ref``)
    and hinge angles [T, D] whose key bodies [T, K, 3] meet ``targets`` [T, K, 3]; returns those four and the fit
    figures (cm). ``segment_start`` [T] bool marks the first frame of each clip of a concatenation (no smoothness
    term spans it; default: frame 0 only)."""
    dev = targets.device
    t_n = targets.shape[0]
    key = torch.tensor(spec.key_body_ids, device=dev)
    w = torch.tensor([cfg.fingertip_weight if cfg.fingertip_marker in n else 1.0 for n in (spec.bodies[b].name for b in spec.key_body_ids)], device=dev)
    feet = torch.tensor(spec.foot_body_ids, device=dev)
    init = torch.tensor(spec.init_dof, dtype=torch.float32, device=dev)
    lo, hi = spec.dof_limits(torch.float32, dev)
    zero = fk(torch.zeros(1, 3, device=dev), torch.tensor([[0.0, 0.0, 0.0, 1.0]], device=dev), init[None])[0]
    foot_h = float(spec.init_root_height + zero[0, feet, 2].min())  # ankle origin height when standing

    root_pos = root_target.detach().clone().requires_grad_(True)
    root_rv = torch.zeros(t_n, 3, device=dev, requires_grad=True)
    q = init.expand(t_n, -1).clone().requires_grad_(True)
    opt = torch.optim.Adam([root_pos, root_rv, q], lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.iterations, eta_min=0.1 * cfg.lr)

    # a second difference at t (frames t-1, t, t+1) stays inside one clip unless t or t+1 starts a clip
    start = segment_start if segment_start is not None else torch.zeros(t_n, dtype=torch.bool, device=dev)
    inside = (~(start[1:-1] | start[2:])).to(targets.dtype)[:, None] if t_n > 2 else None

    def second_diff(x: torch.Tensor) -> torch.Tensor:
        return ((x[2:] - 2.0 * x[1:-1] + x[:-2]).square() * inside).sum() if inside is not None else x.sum() * 0.0

    def pose() -> tuple[torch.Tensor, torch.Tensor]:
        quat = quat_normalize(quat_mul(quat_from_rotvec(root_rv), root_quat_ref))
        return quat, fk(root_pos, quat, q)[0]

    for it in range(cfg.iterations):
        _, pos = pose()
        kp = pos[:, key]
        fit = ((kp - targets).square().sum(-1) * w).sum()
        fz = pos[:, feet, 2]
        ground = ((fz.min(dim=1).values - foot_h).square() + (foot_h - fz).clamp_min(0.0).square().sum(-1)).sum()
        loss = (fit + cfg.ground_weight * ground + cfg.root_rotation_weight * root_rv.square().sum()
                + cfg.smooth_weight * (second_diff(root_pos) + second_diff(q)) + cfg.pose_weight * (q - init).square().sum())
        opt.zero_grad(set_to_none=True)
        (loss / t_n).backward()
        opt.step()
        sched.step()
        with torch.no_grad():
            q.copy_(torch.maximum(torch.minimum(q, hi), lo))
        if log_every and it % log_every == 0:
            fit_cm = 100 * float((kp - targets).detach().norm(dim=-1).mean())
            print(f"iteration {it}: loss/frame {float(loss.detach()) / t_n:.5f}, fit {fit_cm:.2f} cm")
    with torch.no_grad():
        quat, pos = pose()
        kp = pos[:, key]
        info = _fit_info(spec, kp, targets, {
            "iterations": cfg.iterations, "foot_height_m": foot_h, "min_ankle_z_m": float(pos[:, feet, 2].min()),
            "root_rotation_deg": math.degrees(float(root_rv.norm(dim=-1).max()))})
    return root_pos.detach().clone(), quat.clone(), q.detach().clone(), kp.clone(), info
