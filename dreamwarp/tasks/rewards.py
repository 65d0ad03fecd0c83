# SPDX-License-Identifier: MIT
"""The teacher reward (docs/task.md#reward): r = r_b * r_o * r_ig * r_cg, a product of exponentials.

Every factor is its own pure function returning [N]; :func:`compute_reward` multiplies them and
returns the per-term breakdown. Errors compare the simulated state with the reference at the
current frame t. Per-body weight w_b = exp(-5 |ref_ig_b|) is ~1 near the object and small far
from it. Source: InterMimic ``_compute_reward`` and its ``compute_*_reward`` helpers.

Quirks reproduced by default (flags in :class:`RewardConfig`):

* r_p: the weight entries set to 1 (meant for ankles/toes) are the *key-body list positions*
  [2, 3, 6, 7] used as 52-body indices, i.e. L_Knee, L_Ankle, R_Knee, R_Ankle
  (``ankle_weight_quirk``; off -> L_Ankle, L_Toe, R_Ankle, R_Toe).
* r_cg other: "other" = range(31) minus the hand ids = bodies 0-16 only (``other_contact_quirk``;
  off -> the 19 non-hand contact bodies 1-16, 33-35).

Both quirks are fixed as the SMPL-X (clip) bodies they touch in InterMimic (:data:`ANKLE_QUIRK_CLIP_BODIES`,
:data:`OTHER_CONTACT_QUIRK_CLIP_BODIES`), not as list positions, so they touch the same bodies on every robot:
a robot that follows the clip's bodies (``clip_bodies``, e.g. the G1) uses its root and its tracked bodies that
follow those clip bodies (the G1: both knees and ankle roll links for r_p; pelvis, hip yaws, knees, ankle rolls,
torso, mid360, left shoulder yaw and elbow for "other").

Deliberate fix: InterMimic's ``quat_to_angle_axis`` wraps 2 acos(w) into (-pi, pi], so a difference
quaternion with w < 0 (the same rotation as -q) yields a *negative* angle and r_r / r_or above 1;
here angles are the rotation angle in [0, pi] (independent of the quaternion sign a simulator
returns).

The IG energy e is an input (a Warp kernel computes it over 21 key bodies x 1024 points at scale);
:func:`ig_energy_reference` is the torch reference for small N.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from dreamwarp.assets.robot import RobotSpec, default_robot, for_robot
from dreamwarp.body_index import index_tensor
from dreamwarp.rotations import heading_quat_inverse, quat_angle, quat_apply, quat_conjugate, quat_mul, quat_normalize
from dreamwarp.tasks.state_types import BodyState


def _intermimic_quirk_bodies() -> tuple[tuple[int, ...], tuple[int, ...]]:
    """InterMimic's two index quirks on its SMPL-X humanoid (``_compute_reward``, docs/sources.md): the positions
    of the feet in ``keyBodies`` and range(len(``contactBodies``)) minus the hands, both used as body indices."""
    s = default_robot()
    ankle = tuple(i for i, b in enumerate(s.key_body_ids) if b in s.foot_body_ids)
    hands = set(s.left_hand_ids) | set(s.right_hand_ids)
    return ankle, tuple(i for i in range(len(s.contact_body_ids)) if i not in hands)


# the clip (SMPL-X) bodies each quirk touches: L_Knee, L_Ankle, R_Knee, R_Ankle (2, 3, 6, 7) and bodies 0-16
# (Pelvis, legs and toes, Torso to Head, L_Thorax, L_Shoulder, L_Elbow)
ANKLE_QUIRK_CLIP_BODIES, OTHER_CONTACT_QUIRK_CLIP_BODIES = _intermimic_quirk_bodies()


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights; defaults = omomo_train.yaml ``rewardWeights`` (docs/task.md#reward)."""

    p: float = 30.0  # key-body position
    r: float = 2.5  # body rotation (omomo_train_new: 1.5)
    pv: float = 0.0  # body linear velocity (disabled)
    rv: float = 0.0  # body angular velocity (disabled)
    op: float = 5.0  # object local position
    or_: float = 0.1  # object local rotation (yaml key "or")
    opv: float = 0.1  # object linear velocity
    orv: float = 0.0  # object angular velocity (disabled)
    ig: float = 5.0  # interaction graph
    cg_hand: float = 5.0
    cg_other: float = 5.0
    cg_all: float = 3.0
    eg1: float = 2e-5  # humanoid joint-acceleration energy
    eg2: float = 2e-5  # object acceleration energy
    eg3: float = 1e-9  # contact-force energy (omomo_train_new: 1e-11)
    ig_weight_decay: float = 5.0  # w_b = exp(-5 |ref_ig|)
    contact_threshold: float = 0.1  # compute_cg_reward contact_thres
    energy_warmup_steps: int = 2  # energy terms = 1 while progress - start <= 2
    fps: float = 30.0  # acc = delta vel * fps_data
    # body sets: the robot's (:meth:`for_robot`; defaults = the default robot's, SMPL-X)
    key_body_ids: tuple[int, ...] = default_robot().key_body_ids
    contact_body_ids: tuple[int, ...] = default_robot().contact_body_ids
    left_hand_ids: tuple[int, ...] = default_robot().left_hand_ids
    right_hand_ids: tuple[int, ...] = default_robot().right_hand_ids
    foot_body_ids: tuple[int, ...] = default_robot().foot_body_ids  # r_p weight 1 with the quirk off: L_Ankle, L_Toe, R_Ankle, R_Toe
    ankle_weight_quirk: bool = True
    other_contact_quirk: bool = True
    # the clip body each robot body follows (RobotSpec.clip_body_ids; None = the clip's own humanoid): where the
    # quirks' clip bodies are on the robot (:meth:`clip_counterparts`)
    clip_bodies: tuple[int, ...] | None = default_robot().clip_body_ids
    # a robot that tracks the clip's bodies through a subset of its own (the G1, docs/task.md#the-g1-and-its-retargeting): r_r over these
    # bodies only (None: every body); set by the robot's config_overrides
    rotation_body_ids: tuple[int, ...] | None = None
    # (lo, hi): every factor clamped to [lo, hi] before the product (DreamMimic's G1 rewards clamp their factors,
    # docs/sources.md#g1; the bounds are not given there); None: no clamp
    factor_clamp: tuple[float, float] | None = None

    @classmethod
    def omomo_train(cls) -> RewardConfig:
        """InterMimic ``omomo_train.yaml`` (train_teacher.sh)."""
        return cls()

    @classmethod
    def omomo_train_new(cls) -> RewardConfig:
        """InterMimic ``omomo_train_new.yaml`` ("high-fidelity"): r 1.5, eg3 1e-11."""
        return cls(r=1.5, eg3=1e-11)

    def for_robot(self, robot: RobotSpec) -> RewardConfig:
        """This config with ``robot``'s body sets and followed clip bodies (see :func:`dreamwarp.assets.robot.for_robot`)."""
        cfg = for_robot(self, robot, _ROBOT_FIELDS)
        if self.clip_bodies == default_robot().clip_body_ids:
            return dataclasses.replace(cfg, clip_bodies=robot.clip_body_ids)
        if self.clip_bodies is not None and len(self.clip_bodies) != robot.num_bodies:
            raise ValueError(f"RewardConfig.clip_bodies has {len(self.clip_bodies)} entries; robot {robot.name!r} has "
                             f"{robot.num_bodies} bodies")
        return cfg

    def clip_counterparts(self, clip_ids: Sequence[int]) -> list[int]:
        """The robot's bodies standing for the clip (SMPL-X) bodies ``clip_ids``: on the clip's own humanoid
        (``clip_bodies`` None) those very bodies, in their order; else, ascending, the root and the tracked (key or
        contact) bodies that follow one of them (an untracked link that merely follows a clip body stands for none)."""
        if self.clip_bodies is None:
            return list(clip_ids)
        wanted = set(clip_ids)
        return [b for b in sorted({0, *self.key_body_ids, *self.contact_body_ids}) if self.clip_bodies[b] in wanted]

    def ankle_weight_ids(self) -> list[int]:
        """Body indices whose r_p weight is forced to 1: the quirk's L_Knee, L_Ankle, R_Knee, R_Ankle on this robot,
        or (quirk off) the key bodies among the feet."""
        if self.ankle_weight_quirk:
            return self.clip_counterparts(ANKLE_QUIRK_CLIP_BODIES)
        return [b for b in self.key_body_ids if b in self.foot_body_ids]

    def other_contact_ids(self) -> list[int]:
        """Body indices of the "other" contact term: the quirk's SMPL-X bodies 0-16 on this robot, or (quirk off)
        the contact bodies; the hands left out."""
        hands = set(self.left_hand_ids) | set(self.right_hand_ids)
        ids = self.clip_counterparts(OTHER_CONTACT_QUIRK_CLIP_BODIES) if self.other_contact_quirk else self.contact_body_ids
        return [b for b in ids if b not in hands]


_ROBOT_FIELDS = {f: f for f in ("key_body_ids", "contact_body_ids", "left_hand_ids", "right_hand_ids", "foot_body_ids")}


# ---------------------------------------------------------------------------- human terms
def ig_body_weights(ref_ig: torch.Tensor, decay: float = 5.0) -> torch.Tensor:
    """w_b = exp(-decay |ref_ig_b|): [N, 52, 3] -> [N, 52]."""
    return torch.exp(-decay * ref_ig.norm(dim=-1))


def position_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_p = exp(-p * mean_k(|dp_k|^2 * w_hp,k)) over the key bodies -> [N]."""
    w = ig_body_weights(ref.ig, cfg.ig_weight_decay).index_fill(1, index_tensor(cfg.ankle_weight_ids(), ref.ig.device), 1.0)
    key = index_tensor(cfg.key_body_ids, w.device)
    err = ((ref.body_pos[:, key] - sim.body_pos[:, key]) ** 2).sum(-1) * w[:, key]
    return torch.exp(-cfg.p * err.mean(-1))


def rotation_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_r = exp(-r * mean_52(angle(ref^-1 q_b) * (1 - w_b))) -> [N]."""
    angle = quat_angle(quat_normalize(quat_mul(quat_conjugate(ref.body_quat), sim.body_quat)))
    w = 1.0 - ig_body_weights(ref.ig, cfg.ig_weight_decay)
    if cfg.rotation_body_ids is not None:
        ids = index_tensor(cfg.rotation_body_ids, angle.device)
        angle, w = angle[:, ids], w[:, ids]
    return torch.exp(-cfg.r * (angle * w).mean(-1))


def body_velocity_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_pv = exp(-pv * mean(dv^2)) over all 52 x 3 body linear velocities -> [N]."""
    return torch.exp(-cfg.pv * ((ref.body_lin_vel - sim.body_lin_vel) ** 2).flatten(1).mean(-1))


def body_angular_velocity_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_rv = exp(-rv * mean(dw^2)) over all 52 x 3 body angular velocities -> [N]."""
    return torch.exp(-cfg.rv * ((ref.body_ang_vel - sim.body_ang_vel) ** 2).flatten(1).mean(-1))


def _warm(steps_since_start: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """1.0 once progress - start > energy_warmup_steps, else 0.0: [N] -> [N, 1]."""
    return (steps_since_start > cfg.energy_warmup_steps).to(torch.float32)[:, None]


def human_energy(
    joint_qd: torch.Tensor, prev_joint_qd: torch.Tensor, steps_since_start: torch.Tensor, cfg: RewardConfig
) -> torch.Tensor:
    """energy_h = exp(-eg1 * mean_153(((qd_t - qd_{t-1}) * fps)^2)), 1 for the first steps -> [N]."""
    acc = (joint_qd - prev_joint_qd) * cfg.fps * _warm(steps_since_start, cfg)
    return torch.exp(-cfg.eg1 * (acc**2).mean(-1))


# ---------------------------------------------------------------------------- object terms
def local_object_pose(root_pos: torch.Tensor, root_quat: torch.Tensor, obj_pos: torch.Tensor, obj_quat: torch.Tensor):
    """Object pose in a root's heading frame: xy relative to the root, z absolute -> ([N, 3], [N, 4])."""
    h = heading_quat_inverse(root_quat)
    rel = torch.cat([obj_pos[:, :2] - root_pos[:, :2], obj_pos[:, 2:]], dim=-1)
    return quat_apply(h, rel), quat_mul(h, obj_quat)


def object_position_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_op = exp(-op * mean_xyz(local position difference^2)), each in its own root's frame -> [N]."""
    p_sim, _ = local_object_pose(sim.root_pos, sim.root_quat, sim.obj_pos, sim.obj_quat)
    p_ref, _ = local_object_pose(ref.root_pos, ref.root_quat, ref.obj_pos, ref.obj_quat)
    return torch.exp(-cfg.op * ((p_ref - p_sim) ** 2).mean(-1))


def object_rotation_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_or = exp(-or * angle between the local object rotations) -> [N]."""
    _, q_sim = local_object_pose(sim.root_pos, sim.root_quat, sim.obj_pos, sim.obj_quat)
    _, q_ref = local_object_pose(ref.root_pos, ref.root_quat, ref.obj_pos, ref.obj_quat)
    return torch.exp(-cfg.or_ * quat_angle(quat_normalize(quat_mul(quat_conjugate(q_ref), q_sim))))


def object_velocity_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_opv = exp(-opv * mean(d obj lin vel^2)) -> [N]."""
    return torch.exp(-cfg.opv * ((ref.obj_lin_vel - sim.obj_lin_vel) ** 2).mean(-1))


def object_angular_velocity_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_orv = exp(-orv * mean(d obj ang vel^2)) -> [N] (weight 0 in the configs)."""
    return torch.exp(-cfg.orv * ((ref.obj_ang_vel - sim.obj_ang_vel) ** 2).mean(-1))


def object_energy(
    obj_lin_vel: torch.Tensor,
    prev_obj_lin_vel: torch.Tensor,
    obj_ang_vel: torch.Tensor,
    prev_obj_ang_vel: torch.Tensor,
    steps_since_start: torch.Tensor,
    cfg: RewardConfig,
) -> torch.Tensor:
    """energy_o = exp(-eg2 mean(lin acc^2)) * exp(-eg2 mean(ang acc^2)), acc = dvel * fps -> [N]."""
    warm = _warm(steps_since_start, cfg)
    lin = (obj_lin_vel - prev_obj_lin_vel) * cfg.fps * warm
    ang = (obj_ang_vel - prev_obj_ang_vel) * cfg.fps * warm
    return torch.exp(-cfg.eg2 * (lin**2).mean(-1)) * torch.exp(-cfg.eg2 * (ang**2).mean(-1))


# ---------------------------------------------------------------------------- interaction graph
def ig_energy_reference(
    key_pos: torch.Tensor, obj_points: torch.Tensor, ref_key_pos: torch.Tensor, ref_obj_points: torch.Tensor
) -> torch.Tensor:
    """Torch reference of the IG energy e (small N only; the kernel does this at scale).

    ig_kn = key_k - point_n for sim and ref ([N, K, 3], [N, P, 3]); w = 1 / clamp(|ig|^2, 0.01)
    normalised over all (k, n), separately for sim (w1) and ref (w2);
    e = 0.5 * sum_kn |ig - ig_ref|^2 (w1 + w2) -> [N].
    """
    ig = key_pos[:, :, None, :] - obj_points[:, None, :, :]
    ig_ref = ref_key_pos[:, :, None, :] - ref_obj_points[:, None, :, :]
    w1 = 1.0 / (ig**2).sum(-1).clamp_min(0.01)
    w1 = w1 / w1.sum(dim=(1, 2), keepdim=True)
    w2 = 1.0 / (ig_ref**2).sum(-1).clamp_min(0.01)
    w2 = w2 / w2.sum(dim=(1, 2), keepdim=True)
    return 0.5 * (((ig - ig_ref) ** 2).sum(-1) * (w1 + w2)).sum(dim=(1, 2))


def interaction_graph_reward(ig_energy: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """r_ig = exp(-ig * e): [N] -> [N]."""
    return torch.exp(-cfg.ig * ig_energy)


# ---------------------------------------------------------------------------- contact graph
def _hand_reward(sim_c: torch.Tensor, ref_c: torch.Tensor, ids: Sequence[int], cfg: RewardConfig) -> torch.Tensor:
    idx = index_tensor(ids, sim_c.device)
    ref_any = (ref_c[:, idx] > cfg.contact_threshold).any(-1).to(sim_c.dtype)  # [N]
    err = ((ref_any[:, None] > cfg.contact_threshold) * (sim_c[:, idx] - ref_any[:, None]).abs()).mean(-1)
    return 0.5 * (1.0 + torch.exp(-cfg.cg_hand * err)) * ref_any + (1.0 - ref_any)


def hand_contact_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_cg,hand: per hand, if the reference hand touches anything 0.5 (1 + exp(-cg_hand mean_16 |c - 1|)), else 1; product -> [N]."""
    return _hand_reward(sim.contact, ref.contact, cfg.left_hand_ids, cfg) * _hand_reward(
        sim.contact, ref.contact, cfg.right_hand_ids, cfg
    )


def other_contact_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_cg,other = exp(-cg_other * mean_other(|c_sim - c_ref| * [c_ref > 0.1])) -> [N]."""
    ids = cfg.other_contact_ids()
    idx = index_tensor(ids, sim.contact.device)
    c_ref, c_sim = ref.contact[:, idx], sim.contact[:, idx]
    err = ((c_sim - c_ref).abs() * (c_ref > cfg.contact_threshold)).mean(-1)
    return torch.exp(-cfg.cg_other * err)


def all_contact_reward(sim: BodyState, ref: BodyState, cfg: RewardConfig) -> torch.Tensor:
    """r_cg,all = exp(-cg_all * mean_52(|[|c_sim| < 0.1] + c_ref| * [c_ref < -0.1])): penalises touching where ref is -1."""
    no_contact = (sim.contact.abs() < cfg.contact_threshold).to(sim.contact.dtype)
    err = ((no_contact + ref.contact).abs() * (ref.contact < -cfg.contact_threshold)).mean(-1)
    return torch.exp(-cfg.cg_all * err)


def contact_energy(contact_force: torch.Tensor, cfg: RewardConfig) -> torch.Tensor:
    """exp(-eg3 * (sum_bodies sum_xyz |F|)^2); accepts forces [N, B, 3] or the precomputed L1 sum [N]."""
    total = contact_force.abs().sum(dim=(-1, -2)) if contact_force.dim() == 3 else contact_force
    return torch.exp(-cfg.eg3 * total**2)


# ---------------------------------------------------------------------------- total
def compute_reward(
    sim: BodyState,
    ref: BodyState,
    prev_sim: BodyState,
    ig_energy: torch.Tensor,
    contact_force: torch.Tensor,
    steps_since_start: torch.Tensor,
    cfg: RewardConfig = RewardConfig(),
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The full reward and its factors.

    sim, ref, prev_sim: bundles of batch shape [N] (ref = reference at the current frame; prev_sim =
    the previous step's sim state, only its joint_qd, obj_lin_vel and obj_ang_vel are read);
    ig_energy [N] (kernel or :func:`ig_energy_reference`); contact_force [N, 52, 3] net forces on
    the humanoid bodies or their L1 sum [N]; steps_since_start [N] = progress - start.
    Returns (reward [N], terms) with keys p, r, pv, rv, energy_h, b, op, or, opv, orv, energy_o, o,
    ig, cg_hand, cg_other, cg_all, energy_c, cg.
    """
    t: dict[str, torch.Tensor] = {}
    t["p"] = position_reward(sim, ref, cfg)
    t["r"] = rotation_reward(sim, ref, cfg)
    t["pv"] = body_velocity_reward(sim, ref, cfg)
    t["rv"] = body_angular_velocity_reward(sim, ref, cfg)
    t["energy_h"] = human_energy(sim.joint_qd, prev_sim.joint_qd, steps_since_start, cfg)
    t["b"] = t["p"] * t["r"] * t["pv"] * t["rv"] * t["energy_h"]
    t["op"] = object_position_reward(sim, ref, cfg)
    t["or"] = object_rotation_reward(sim, ref, cfg)
    t["opv"] = object_velocity_reward(sim, ref, cfg)
    t["orv"] = object_angular_velocity_reward(sim, ref, cfg)
    t["energy_o"] = object_energy(
        sim.obj_lin_vel, prev_sim.obj_lin_vel, sim.obj_ang_vel, prev_sim.obj_ang_vel, steps_since_start, cfg
    )
    t["o"] = t["op"] * t["or"] * t["opv"] * t["orv"] * t["energy_o"]
    t["ig"] = interaction_graph_reward(ig_energy, cfg)
    t["cg_hand"] = hand_contact_reward(sim, ref, cfg)
    t["cg_other"] = other_contact_reward(sim, ref, cfg)
    t["cg_all"] = all_contact_reward(sim, ref, cfg)
    t["energy_c"] = contact_energy(contact_force, cfg)
    if cfg.factor_clamp is not None:
        lo, hi = cfg.factor_clamp
        t = {k: v.clamp(lo, hi) for k, v in t.items()}
        t["b"] = t["p"] * t["r"] * t["pv"] * t["rv"] * t["energy_h"]
        t["o"] = t["op"] * t["or"] * t["opv"] * t["orv"] * t["energy_o"]
    t["cg"] = t["cg_hand"] * t["cg_other"] * t["cg_all"] * t["energy_c"]
    reward = t["b"] * t["o"] * t["ig"] * t["cg"]
    return reward, t

