# SPDX-License-Identifier: MIT
"""The privileged teacher observation (docs/task.md#teacher-observation): 2 x 1599 = 3198 values.

``teacher_observation(sim, ref, cfg)`` concatenates one *iteration* per reference offset
(t+1, t+16): each iteration compares the current simulated state with the reference frame
``min(t + offset, L - 1)`` (:func:`reference_frame_indices`). Everything "local" is rotated into the
root heading frame of the simulated humanoid (yaw-only inverse ``h``); rotations are encoded as
6-D tan-norm (rotated x and z axes). Per iteration, in order (dims for the default body sets):

====  ================================================================================  ====
 #    component                                                                          dim
====  ================================================================================  ====
 1    root height (world z)                                                                1
 2    body positions - root, heading frame, root row removed (51 x 3)                    153
 3    body rotations h * q_b, tan-norm (52 x 6)                                          312
 4    body linear velocities, heading frame (52 x 3)                                     156
 5    body angular velocities, heading frame (52 x 3)                                    156
 6    sim contact flags of the 31 contact bodies                                          31
 7    ref - sim key-body positions (21 x 3), heading frame                                63
 8    h * (ref^-1 * sim) * h^-1 for the 22 no-hand bodies, tan-norm (see quirks)        132
 9    contact diff ref * ((ref + 1) / 2 - sim), 31 contact bodies                         31
 10   key-body positions - root (21 x 3), heading frame: SIM state by default (quirk)     63
 11   ref rotations h * q_ref of the 22 no-hand bodies, tan-norm                         132
 12   ref - sim key-body linear velocities (21 x 3), heading frame                        63
 13   ref - sim angular velocities of the 22 no-hand bodies, heading frame                66
 14   object linear and angular velocity, heading frame                                 3 + 3
 15   ref - sim object position (heading); h * (ref^-1 * sim) * h^-1 object, tan-norm   3 + 6
 16   ref - sim object linear and angular velocity, heading frame                       3 + 3
 17   sim IG of all 52 bodies, v -> v / (|v| + 1e-6) * exp(-5 |v|)                      156
 18   ref IG - sim IG (same transform) of the 21 key bodies                              63
====  ================================================================================  ====

Quirks (InterMimic ``compute_humanoid_observations_max`` / ``compute_obj_observations`` /
``_compute_ig_obs``), each reproduced by default and switchable in :class:`TeacherObsConfig`:

* item 10 is named ``local_ref_body_pos`` in the reference code but reads the simulated key bodies;
  ``key_pos_from_reference=True`` uses the reference key bodies instead (still relative to the sim
  root). Reproduced because the specialist teachers are trained from scratch with this layout and
  reproducing keeps the observation comparable to InterMimic's; the fix is one flag.
* The reference IG is precomputed at load time in the *reference* root's heading frame, while the
  sim IG uses the sim root's heading: ``ref_ig_frame="reference"`` (default) or ``"sim"``.
* Items 8 and 15 (rotation differences) conjugate the body-local difference ref^-1 * sim by the
  heading, h (ref^-1 sim) h^-1, which makes them depend on the world yaw (every other item is
  invariant to a world yaw + horizontal shift). ``rotation_diff="intermimic"`` (default) reproduces
  it; ``"heading"`` uses the world-frame difference h (sim ref^-1) h^-1, which is invariant.
* ``local_root_obs=False`` (omomo_train.yaml) keeps the root's rotation in the heading frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from dreamwarp.assets.robot import RobotSpec, default_robot, for_robot
from dreamwarp.body_index import index_tensor
from dreamwarp.rotations import (
    heading_quat_inverse,
    quat_apply,
    quat_conjugate,
    quat_mul,
    quat_normalize,
    quat_to_tan_norm,
)
from dreamwarp.tasks.state_types import BodyState


@dataclass(frozen=True)
class TeacherObsConfig:
    """Teacher observation settings; defaults reproduce InterMimic's omomo_train teacher."""

    offsets: tuple[int, ...] = (1, 16)  # docs/task.md#teacher-observation: concat(iter(t+1), iter(t+16))
    # the robot's body sets and count (for_robot; defaults: the default robot, SMPL-X)
    key_body_ids: tuple[int, ...] = default_robot().key_body_ids  # B.4 keyBodies (21)
    contact_body_ids: tuple[int, ...] = default_robot().contact_body_ids  # B.4 contactBodies (31)
    no_hand_body_ids: tuple[int, ...] = default_robot().no_hand_body_ids  # D.2 item 8: bodies 0-17, 33-36 (22)
    num_bodies: int = default_robot().num_bodies  # 52
    root_height_obs: bool = True  # humanoid.py rootHeightObs (default True)
    local_root_obs: bool = False  # omomo_train.yaml localRootObs: False
    key_pos_from_reference: bool = False  # item 10 quirk: False = InterMimic (sim key bodies)
    ref_ig_frame: str = "reference"  # "reference" (InterMimic, ref root heading) or "sim"
    ig_decay: float = 5.0  # D.2 item 17: v / |v| * exp(-5 |v|)
    ig_eps: float = 1e-6  # _compute_ig_obs: ig / (|ig| + 1e-6)
    ig_sign: float = 1.0  # +1 = InterMimic's compute_sdf sign (body - point, as BodyState.ig); -1 flips it
    rotation_diff: str = "intermimic"  # items 8, 15: "intermimic" h (ref^-1 sim) h^-1 or "heading" h (sim ref^-1) h^-1

    def __post_init__(self) -> None:
        if self.rotation_diff not in ("intermimic", "heading"):
            raise ValueError(f"rotation_diff must be 'intermimic' or 'heading', got {self.rotation_diff!r}")
        if self.ref_ig_frame not in ("reference", "sim"):
            raise ValueError(f"ref_ig_frame must be 'reference' or 'sim', got {self.ref_ig_frame!r}")
        if not self.offsets:
            raise ValueError("TeacherObsConfig.offsets must name at least one reference offset")
        for name in ("key_body_ids", "contact_body_ids", "no_hand_body_ids"):
            ids = getattr(self, name)
            if any(i < 0 or i >= self.num_bodies for i in ids):
                raise ValueError(f"TeacherObsConfig.{name} has ids outside [0, {self.num_bodies}): {ids}")

    def for_robot(self, robot: RobotSpec) -> TeacherObsConfig:
        """This config with ``robot``'s body sets and count (see :func:`dreamwarp.assets.robot.for_robot`)."""
        return for_robot(self, robot, {"key_body_ids": "key_body_ids", "contact_body_ids": "contact_body_ids",
                                       "no_hand_body_ids": "no_hand_body_ids", "num_bodies": "num_bodies"})


def teacher_obs_layout(cfg: TeacherObsConfig = TeacherObsConfig()) -> list[tuple[str, int]]:
    """(name, dim) of each component of ONE iteration, in concatenation order."""
    nk, nc, nh, nb = len(cfg.key_body_ids), len(cfg.contact_body_ids), len(cfg.no_hand_body_ids), cfg.num_bodies
    return [
        ("root_height", 1),
        ("local_body_pos", (nb - 1) * 3),
        ("local_body_rot", nb * 6),
        ("local_body_vel", nb * 3),
        ("local_body_ang_vel", nb * 3),
        ("contact", nc),
        ("diff_key_body_pos", nk * 3),
        ("diff_no_hand_body_rot", nh * 6),
        ("diff_contact", nc),
        ("local_key_body_pos", nk * 3),
        ("local_ref_no_hand_body_rot", nh * 6),
        ("diff_key_body_vel", nk * 3),
        ("diff_no_hand_body_ang_vel", nh * 3),
        ("local_obj_vel", 3),
        ("local_obj_ang_vel", 3),
        ("diff_obj_pos", 3),
        ("diff_obj_rot", 6),
        ("diff_obj_vel", 3),
        ("diff_obj_ang_vel", 3),
        ("ig", nb * 3),
        ("diff_key_body_ig", nk * 3),
    ]


def teacher_obs_slices(cfg: TeacherObsConfig = TeacherObsConfig()) -> dict[str, slice]:
    """Slice of each component inside one iteration vector."""
    out, start = {}, 0
    for name, dim in teacher_obs_layout(cfg):
        out[name] = slice(start, start + dim)
        start += dim
    return out


def teacher_obs_dim(cfg: TeacherObsConfig = TeacherObsConfig()) -> int:
    """Total observation size: per-iteration size x number of offsets (3198 by default)."""
    return sum(d for _, d in teacher_obs_layout(cfg)) * len(cfg.offsets)


def reference_frame_indices(progress: torch.Tensor, clip_length: torch.Tensor, offsets: Sequence[int]) -> torch.Tensor:
    """Reference frames ``min(t + offset, L - 1)``: [N], [N] -> [N, K] long."""
    off = index_tensor(offsets, progress.device)
    return torch.minimum(progress[:, None].long() + off[None, :], (clip_length.long() - 1)[:, None])


# ---------------------------------------------------------------------------- building blocks
def rotate_vectors(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate [N, B, 3] vectors by one quaternion per env [N, 4]."""
    return quat_apply(q[:, None, :].expand(v.shape[:-1] + (4,)), v)


def heading_frame_rotations(heading_inv: torch.Tensor, quats: torch.Tensor) -> torch.Tensor:
    """h * q for [N, B, 4] body rotations -> [N, B, 4]."""
    return quat_mul(heading_inv[:, None, :].expand_as(quats), quats)


def rotation_difference_in_heading(
    heading_inv: torch.Tensor, ref_q: torch.Tensor, sim_q: torch.Tensor, mode: str = "intermimic"
) -> torch.Tensor:
    """Rotation difference conjugated into the heading frame: [N, 4], [N, B, 4] x2 -> [N, B, 4].

    ``intermimic``: h (ref^-1 sim) h^-1 (the reference code; not yaw-invariant);
    ``heading``: h (sim ref^-1) h^-1 (world-frame difference in the heading frame; yaw-invariant).
    """
    h = heading_inv[:, None, :].expand_as(sim_q)
    if mode == "intermimic":
        diff = quat_mul(quat_conjugate(ref_q), sim_q)
    else:
        diff = quat_mul(sim_q, quat_conjugate(ref_q))
    return quat_mul(quat_mul(h, quat_normalize(diff)), quat_conjugate(h))


def contact_difference(ref_contact: torch.Tensor, sim_contact: torch.Tensor) -> torch.Tensor:
    """ref * ((ref + 1) / 2 - sim): 0 where unconstrained (ref 0); +-1 for a mismatch. [N, C]."""
    return ref_contact * ((ref_contact + 1.0) * 0.5 - sim_contact)


def ig_transform(v: torch.Tensor, decay: float = 5.0, eps: float = 1e-6) -> torch.Tensor:
    """Interaction-graph encoding v / (|v| + eps) * exp(-decay |v|): [..., 3] -> [..., 3]."""
    n = v.norm(dim=-1, keepdim=True)
    return v / (n + eps) * torch.exp(-decay * n)


def nearest_point_vectors(body_pos: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Torch reference of the IG kernel (``compute_sdf``): body - nearest point, [N, B, 3], [N, P, 3] -> [N, B, 3]."""
    d = body_pos[:, :, None, :] - points[:, None, :, :]  # [N, B, P, 3]
    idx = d.norm(dim=-1).argmin(dim=-1)  # [N, B]
    return torch.gather(d, 2, idx[..., None, None].expand(idx.shape + (1, 3))).squeeze(2)


# ---------------------------------------------------------------------------- one iteration
def teacher_observation_iter(sim: BodyState, ref: BodyState, cfg: TeacherObsConfig = TeacherObsConfig()) -> torch.Tensor:
    """One iteration of D.2 for sim and ref bundles of batch shape [N] -> [N, 1599]."""
    n = sim.root_pos.shape[0]
    dev = sim.device
    key, con, nh = (index_tensor(cfg.key_body_ids, dev), index_tensor(cfg.contact_body_ids, dev),
                    index_tensor(cfg.no_hand_body_ids, dev))
    root_pos, root_quat = sim.body_pos[:, 0], sim.body_quat[:, 0]  # reference code reads body 0
    h = heading_quat_inverse(root_quat)  # [N, 4]

    root_h = root_pos[:, 2:3] if cfg.root_height_obs else torch.zeros_like(root_pos[:, 2:3])
    local_pos = rotate_vectors(h, sim.body_pos - root_pos[:, None])[:, 1:].reshape(n, -1)
    local_rot = quat_to_tan_norm(heading_frame_rotations(h, sim.body_quat))  # [N, 52, 6]
    if cfg.local_root_obs:
        local_rot = local_rot.clone()
        local_rot[:, 0] = quat_to_tan_norm(root_quat)
    local_vel = rotate_vectors(h, sim.body_lin_vel).reshape(n, -1)
    local_ang_vel = rotate_vectors(h, sim.body_ang_vel).reshape(n, -1)
    contact = sim.contact[:, con]

    diff_key_pos = rotate_vectors(h, ref.body_pos[:, key] - sim.body_pos[:, key]).reshape(n, -1)
    diff_q = rotation_difference_in_heading(h, ref.body_quat[:, nh], sim.body_quat[:, nh], cfg.rotation_diff)
    diff_rot = quat_to_tan_norm(diff_q).reshape(n, -1)
    diff_contact = contact_difference(ref.contact[:, con], contact)
    key_src = ref.body_pos[:, key] if cfg.key_pos_from_reference else sim.body_pos[:, key]
    local_key_pos = rotate_vectors(h, key_src - root_pos[:, None]).reshape(n, -1)
    local_ref_rot = quat_to_tan_norm(heading_frame_rotations(h, ref.body_quat[:, nh])).reshape(n, -1)
    diff_key_vel = rotate_vectors(h, ref.body_lin_vel[:, key] - sim.body_lin_vel[:, key]).reshape(n, -1)
    diff_ang_vel = rotate_vectors(h, ref.body_ang_vel[:, nh] - sim.body_ang_vel[:, nh]).reshape(n, -1)

    # object (compute_obj_observations): no absolute object position enters the observation
    obj_vel = quat_apply(h, sim.obj_lin_vel)
    obj_ang_vel = quat_apply(h, sim.obj_ang_vel)
    diff_obj_pos = quat_apply(h, ref.obj_pos - sim.obj_pos)
    diff_obj_rot = quat_to_tan_norm(
        rotation_difference_in_heading(h, ref.obj_quat[:, None], sim.obj_quat[:, None], cfg.rotation_diff)
    )[:, 0]
    diff_obj_vel = quat_apply(h, ref.obj_lin_vel - sim.obj_lin_vel)
    diff_obj_ang_vel = quat_apply(h, ref.obj_ang_vel - sim.obj_ang_vel)

    # interaction graph (_compute_ig_obs)
    sim_ig = ig_transform(cfg.ig_sign * rotate_vectors(h, sim.ig), cfg.ig_decay, cfg.ig_eps)  # [N, 52, 3]
    h_ref = heading_quat_inverse(ref.body_quat[:, 0]) if cfg.ref_ig_frame == "reference" else h
    ref_ig = ig_transform(cfg.ig_sign * rotate_vectors(h_ref, ref.ig[:, key]), cfg.ig_decay, cfg.ig_eps)
    diff_ig = (ref_ig - sim_ig[:, key]).reshape(n, -1)

    return torch.cat(
        [
            root_h, local_pos, local_rot.reshape(n, -1), local_vel, local_ang_vel, contact,
            diff_key_pos, diff_rot, diff_contact, local_key_pos, local_ref_rot, diff_key_vel, diff_ang_vel,
            obj_vel, obj_ang_vel, diff_obj_pos, diff_obj_rot, diff_obj_vel, diff_obj_ang_vel,
            sim_ig.reshape(n, -1), diff_ig,
        ],
        dim=-1,
    )


def teacher_observation(sim: BodyState, ref: BodyState, cfg: TeacherObsConfig = TeacherObsConfig()) -> torch.Tensor:
    """Full teacher observation: sim [N], ref [N, K] (K = len(cfg.offsets)) -> [N, K * 1599]."""
    if len(ref.batch_shape) != 2 or ref.batch_shape[1] != len(cfg.offsets):
        raise ValueError(
            f"teacher_observation: reference batch shape {tuple(ref.batch_shape)} must be [N, {len(cfg.offsets)}] "
            f"(one frame per offset {cfg.offsets})"
        )
    if ref.batch_shape[0] != sim.batch_shape[0]:
        raise ValueError(f"teacher_observation: {sim.batch_shape[0]} sim envs but {ref.batch_shape[0]} reference envs")
    return torch.cat([teacher_observation_iter(sim, ref.at(k), cfg) for k in range(len(cfg.offsets))], dim=-1)
