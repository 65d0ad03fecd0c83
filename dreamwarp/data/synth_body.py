# SPDX-License-Identifier: MIT
"""Whole-body motion of the generic SMPL-X humanoid from a plan: posture, gait, leg and arm IK, FK.

A :class:`BodyPlan` gives per frame the ground path and heading, the walking ranges, a nominal
pelvis height, the pelvis and spine pitch, and for each hand either a free (hanging, swinging) pose
or a contact on a surface (point, outward normal, finger direction), blended by a weight.
:func:`build_body` places footsteps along the path (:func:`dreamwarp.data.synth_motion.plan_footsteps`),
lowers the pelvis where a leg could not reach its foot, solves legs and arms with analytic two-link
IK, and runs :func:`dreamwarp.assets.kinematics.forward_kinematics` on the generic skeleton, so body
poses and joint rotations are mutually exact. Feet are flat: their soles lie on the floor in stance.
Fingers keep their rest pose (OMOMO's hand DoFs are all zero, docs/task.md#clip-format); a hand's contact
frame is the plane touching the palm heel and the fingertips (:func:`hand_frame`). The forearm's
twist is shared between elbow and wrist.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch

from dreamwarp.assets.kinematics import forward_kinematics
from dreamwarp.data.clip import CLIP_ROBOT
from dreamwarp.data.synth_contact import geom_samples
from dreamwarp.data.synth_motion import (
    DTYPE,
    TwoLink,
    axis_quat,
    frame_quat,
    heading_vectors,
    lower_envelope,
    plan_footsteps,
    smooth,
    yaw_quat,
)
from dreamwarp.rotations import quat_apply, quat_conjugate, quat_from_axis_angle, quat_mul, quat_normalize

FPS = 30.0  # docs/task.md#clip-format
LEG_REACH = 0.995  # hip-ankle distance at most this fraction of the leg's reach (knee bent >= ~11 deg)
PALM_GAP = 0.003  # m between a hand's contact plane and the surface it touches
APPROACH = 0.06  # m a reaching hand bulges out along the surface normal halfway through the reach
HANG = 0.95  # a free arm's shoulder-wrist distance as a fraction of its reach (elbow slightly bent)
FREE_WRIST_MIN_Z = 0.3  # m: a free wrist stays this high, so the fingers keep off the floor when squatting

LEGS = tuple(tuple(CLIP_ROBOT.body_index(f"{s}_{n}") for n in ("Hip", "Knee", "Ankle", "Toe")) for s in "LR")  # left, right
ARMS = tuple(tuple(CLIP_ROBOT.body_index(f"{s}_{n}") for n in ("Thorax", "Shoulder", "Elbow", "Wrist")) for s in "LR")
SPINE = tuple(CLIP_ROBOT.body_index(n) for n in ("Torso", "Spine", "Chest"))
NECK = CLIP_ROBOT.body_index("Neck")
SIDES = (1.0, -1.0)  # left, right: sign of the lateral axis


def _offsets() -> torch.Tensor:
    return CLIP_ROBOT.generic_offsets(DTYPE)


@functools.lru_cache(maxsize=None)
def leg_chain(i: int) -> TwoLink:
    """Hip -> knee -> ankle of leg ``i`` (0 left, 1 right); the knee bends about its y axis."""
    off = _offsets()
    _, knee, ankle, _ = LEGS[i]
    return TwoLink(tuple(off[knee].tolist()), tuple(off[ankle].tolist()), (0.0, 1.0, 0.0), 1.0)


@functools.lru_cache(maxsize=None)
def arm_chain(i: int) -> TwoLink:
    """Shoulder -> elbow -> wrist of arm ``i``; the elbow bends about its z axis (forearm toward +x in the T-pose)."""
    off = _offsets()
    _, _, elbow, wrist = ARMS[i]
    return TwoLink(tuple(off[elbow].tolist()), tuple(off[wrist].tolist()), (0.0, 0.0, 1.0), -SIDES[i])


@functools.lru_cache(maxsize=None)
def ankle_height(i: int) -> float:
    """Height of the ankle joint above the floor when the foot (ankle and toe boxes, toe unbent) is flat, m."""
    _, _, ankle, toe = LEGS[i]
    off = _offsets()
    ga, gt = CLIP_ROBOT.bodies[ankle].geom, CLIP_ROBOT.bodies[toe].geom
    low = min(ga.a[2] - ga.size[2], float(off[toe, 2]) + gt.a[2] - gt.size[2])
    return -low


@dataclass(frozen=True)
class HandFrame:
    """A hand's contact frame in its wrist frame (fingers unbent): the palm ``normal`` (toward a touched
    surface), the ``finger`` direction in the contact plane and the ``contact`` point on that plane.
    The plane supports every hand geom: no hand sample lies beyond it."""

    normal: torch.Tensor  # [3]
    finger: torch.Tensor  # [3]
    contact: torch.Tensor  # [3]


@functools.lru_cache(maxsize=None)
def hand_frame(i: int) -> HandFrame:
    """Contact frame of hand ``i`` (0 left, 1 right): the plane through the palm heel and the middle fingertip."""
    off = _offsets()
    wrist = ARMS[i][3]
    parents = [b.parent for b in CLIP_ROBOT.bodies]
    names = [b.name for b in CLIP_ROBOT.bodies]
    # rest-pose body positions in the wrist frame (all finger rotations identity)
    rel: dict[int, torch.Tensor] = {wrist: torch.zeros(3, dtype=DTYPE)}
    for b in range(wrist + 1, len(CLIP_ROBOT.bodies)):
        p = parents[b]
        if p is not None and names.index(p) in rel:
            rel[b] = rel[names.index(p)] + off[b]
    bid, pts, rad = geom_samples()
    keep = torch.tensor([int(b) in rel for b in bid])
    hand_pts = torch.stack([rel[int(b)] for b in bid[keep]]) + pts[keep]
    hand_rad = rad[keep]
    palm = CLIP_ROBOT.bodies[wrist].geom
    centre = torch.tensor(palm.a, dtype=DTYPE)
    side = SIDES[i]
    heel = centre + torch.tensor([0.0, -side * palm.size[1], -palm.size[2]], dtype=DTYPE)
    tip_body = names.index(f"{'LR'[i]}_Middle3")
    tip_geom = CLIP_ROBOT.bodies[tip_body].geom
    tip = rel[tip_body] + torch.tensor(tip_geom.b, dtype=DTYPE) - torch.tensor([0.0, 0.0, tip_geom.size[0]], dtype=DTYPE)
    finger = (tip - heel) / (tip - heel).norm()
    down = torch.tensor([0.0, 0.0, -1.0], dtype=DTYPE)
    normal = down - (down @ finger) * finger
    normal = normal / normal.norm()
    support = float((hand_pts @ normal + hand_rad).max())
    contact = centre + (support - centre @ normal) * normal
    return HandFrame(normal, finger, contact)


def _touch_quat(i: int, normal: torch.Tensor, finger: torch.Tensor) -> torch.Tensor:
    """World rotation of wrist ``i`` with its palm on a surface of outward ``normal`` [..., 3], fingers along ``finger``."""
    hf = hand_frame(i)
    return frame_quat(hf.normal.expand_as(normal), hf.finger.expand_as(normal), -normal, finger)


def wrist_offset(i: int, normal: torch.Tensor, finger: torch.Tensor) -> torch.Tensor:
    """Wrist joint position minus the touched surface point, for hand ``i`` on a surface [..., 3] -> [..., 3]."""
    q = _touch_quat(i, normal, finger)
    return PALM_GAP * normal - quat_apply(q, hand_frame(i).contact.expand_as(normal))


def posture_shoulders(height: float, pelvis_pitch: float, spine_pitch: float, neck_pitch: float = 0.0,
                      pelvis_back: float = 0.0) -> torch.Tensor:
    """Shoulder joint positions [2, 3] (left, right) for a posture, path point at the origin heading +x
    (pelvis at (-pelvis_back, 0, height))."""
    one = lambda v: torch.tensor([v], dtype=DTYPE)  # noqa: E731
    local = torch.zeros(1, CLIP_ROBOT.num_joints, 4, dtype=DTYPE)
    local[..., 3] = 1.0
    for b in SPINE:
        local[:, b - 1] = axis_quat((0.0, 1.0, 0.0), one(spine_pitch / len(SPINE)))
    local[:, NECK - 1] = axis_quat((0.0, 1.0, 0.0), one(neck_pitch))
    root = torch.tensor([[-pelvis_back, 0.0, height]], dtype=DTYPE)
    pos, _ = forward_kinematics(root, axis_quat((0.0, 1.0, 0.0), one(pelvis_pitch)), local, _offsets(), CLIP_ROBOT.parents)
    return pos[0, [ARMS[0][1], ARMS[1][1]]]


def twist_angle(q: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """Angle [T] of the twist of rotations q [T, 4] about unit axes [T, 3] (swing-twist decomposition), in (-pi, pi]."""
    proj = (q[..., :3] * axis).sum(-1)
    return 2.0 * torch.atan2(proj, q[..., 3])


def slerp(q0: torch.Tensor, q1: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation of unit quaternions [T, 4] by weights [T] (0 -> q0, 1 -> q1)."""
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    theta = torch.acos(dot.abs().clamp(max=1.0))
    s = torch.sin(theta)
    w = w[:, None]
    small = s < 1e-6
    a = torch.where(small, 1.0 - w, torch.sin((1.0 - w) * theta) / s.clamp_min(1e-12))
    b = torch.where(small, w, torch.sin(w * theta) / s.clamp_min(1e-12))
    return quat_normalize(a * q0 + b * q1)


@dataclass
class HandPlan:
    """One hand's target, world frame: ``weight`` [T] blends the free pose (0) into the contact (1)."""

    weight: torch.Tensor  # [T]
    point: torch.Tensor  # [T, 3] surface point under the palm
    normal: torch.Tensor  # [T, 3] outward surface normal there
    finger: torch.Tensor  # [T, 3] finger direction along the surface
    pole: torch.Tensor  # [T, 3] direction the elbow points to while on the surface
    free_offset: torch.Tensor | None = None  # [T, 3] shift of the free wrist target (e.g. to keep clear of the object)
    approach: float = APPROACH  # m the reaching hand bulges out along the normal halfway (clears edges)


@dataclass
class BodyPlan:
    """Per-frame intent for :func:`build_body`; T frames, angles in rad, lengths in m."""

    pelvis_xy: torch.Tensor  # [T, 2]
    heading: torch.Tensor  # [T]
    walks: list[tuple[int, int]]  # frame ranges of walking
    height: torch.Tensor  # [T] nominal pelvis height (lowered where the legs cannot reach)
    pelvis_pitch: torch.Tensor  # [T] forward tilt of the pelvis
    spine_pitch: torch.Tensor  # [T] forward bend spread over Torso, Spine, Chest
    neck_pitch: torch.Tensor  # [T]
    pelvis_back: torch.Tensor  # [T] m the pelvis sits behind the path (the feet stay around the path)
    hands: tuple[HandPlan, HandPlan]  # left, right
    half_width: float = 0.1  # lateral distance of a footprint from the path
    max_step: float = 0.45  # m between successive footprints
    arm_swing: float = 0.4  # free-hand forward swing per metre of the opposite foot's lead


@dataclass
class BodyMotion:
    """Kinematic result: root pose, local rotations [T, 51, 4], body poses [T, 52, ...], planned stance [T, 2],
    and the reach ratios (target distance / chain reach) of legs and arms [T, 2]."""

    root_pos: torch.Tensor
    root_quat: torch.Tensor
    local_quat: torch.Tensor
    body_pos: torch.Tensor
    body_quat: torch.Tensor
    stance: torch.Tensor
    leg_reach: torch.Tensor
    arm_reach: torch.Tensor


def build_body(plan: BodyPlan) -> BodyMotion:
    """Solve the plan for the generic humanoid (see the module doc); all float64."""
    t = plan.heading.shape[0]
    off = _offsets()
    fwd, left = heading_vectors(plan.heading)
    ey = (0.0, 1.0, 0.0)
    q_pelvis = quat_mul(yaw_quat(plan.heading), axis_quat(ey, plan.pelvis_pitch))
    hip_off = [quat_apply(q_pelvis, off[LEGS[i][0]].expand(t, 3)) for i in range(2)]
    centre = plan.pelvis_xy  # the feet step around the path; the pelvis may sit behind it (hip hinge)
    steps = plan_footsteps(centre, plan.heading, plan.walks, half_width=plan.half_width,
                           ankle_height=(ankle_height(0), ankle_height(1)), fps=FPS, max_step=plan.max_step)
    # lateral sway toward the stance foot
    w = steps.stance.to(DTYPE)
    support = (w[..., None] * steps.ankle_pos[..., :2]).sum(1) / w.sum(1, keepdim=True).clamp_min(1.0)
    sway = smooth(0.3 * ((support - centre) * left[:, :2]).sum(-1), 4)
    pelvis_xy = plan.pelvis_xy + sway[:, None] * left[:, :2] - plan.pelvis_back[:, None] * fwd[:, :2]
    # pelvis height: nominal, lowered so both ankle targets stay reachable
    bound = plan.height.clone()
    for i in range(2):
        reach = LEG_REACH * leg_chain(i).max_reach
        horiz = (pelvis_xy + hip_off[i][:, :2] - steps.ankle_pos[:, i, :2]).norm(dim=-1)
        if bool((horiz > reach).any()):
            f = int((horiz > reach).nonzero()[0])
            raise ValueError(f"synthetic gait: foot {i} target {float(horiz[f]):.3f} m from the hip at frame {f}, "
                             "beyond the leg's reach")
        bound = torch.minimum(bound, steps.ankle_pos[:, i, 2] + torch.sqrt(reach**2 - horiz**2) - hip_off[i][:, 2])
    root_pos = torch.cat([pelvis_xy, lower_envelope(bound, 3)[:, None]], -1)
    local = torch.zeros(t, CLIP_ROBOT.num_joints, 4, dtype=DTYPE)
    local[..., 3] = 1.0
    for b in SPINE:
        local[:, b - 1] = axis_quat(ey, plan.spine_pitch / len(SPINE))
    local[:, NECK - 1] = axis_quat(ey, plan.neck_pitch)
    body_pos, body_quat = forward_kinematics(root_pos, q_pelvis, local, off, CLIP_ROBOT.parents)
    leg_reach = torch.zeros(t, 2, dtype=DTYPE)
    for i, (hip, knee, ankle, _) in enumerate(LEGS):
        pole = fwd + 0.1 * SIDES[i] * left
        q_hip, theta, leg_reach[:, i] = leg_chain(i).solve(body_pos[:, hip], steps.ankle_pos[:, i], pole)
        local[:, hip - 1] = quat_mul(quat_conjugate(q_pelvis), q_hip)
        local[:, knee - 1] = axis_quat(ey, theta)
        q_knee = quat_mul(q_hip, local[:, knee - 1])
        local[:, ankle - 1] = quat_mul(quat_conjugate(q_knee), yaw_quat(steps.yaw[:, i]))
    arm_reach = torch.zeros(t, 2, dtype=DTYPE)
    down = torch.tensor([0.0, 0.0, -1.0], dtype=DTYPE).expand(t, 3)
    for i, (thorax, shoulder, elbow, wrist) in enumerate(ARMS):
        chain, hf, hp, side = arm_chain(i), hand_frame(i), plan.hands[i], SIDES[i]
        base = body_pos[:, shoulder]
        lead = ((steps.ankle_pos[:, i, :2] - centre) * fwd[:, :2]).sum(-1)
        swing = -plan.arm_swing * smooth(lead, 3)
        free_dir = down + fwd * swing[:, None] + side * 0.12 * left
        free_pos = base + HANG * chain.max_reach * free_dir / free_dir.norm(dim=-1, keepdim=True)
        if hp.free_offset is not None:
            free_pos = free_pos + hp.free_offset
        free_pos = torch.cat([free_pos[:, :2], free_pos[:, 2:].clamp_min(FREE_WRIST_MIN_Z)], -1)
        q_touch = _touch_quat(i, hp.normal, hp.finger)
        touch_pos = hp.point + PALM_GAP * hp.normal - quat_apply(q_touch, hf.contact.expand(t, 3))
        wt = hp.weight[:, None]
        target = (1 - wt) * free_pos + wt * touch_pos + 4.0 * wt * (1 - wt) * hp.approach * hp.normal
        pole = (1 - wt) * (-fwd + 0.3 * side * left) + wt * hp.pole
        q_sh, theta, arm_reach[:, i] = chain.solve(base, target, pole)
        local[:, shoulder - 1] = quat_mul(quat_conjugate(body_quat[:, thorax]), q_sh)
        local[:, elbow - 1] = axis_quat((0.0, 0.0, 1.0), theta)
        q_forearm = quat_mul(q_sh, local[:, elbow - 1])  # a free hand keeps the T-pose wrist (local identity)
        q_wrist = quat_mul(quat_conjugate(q_forearm), slerp(q_forearm, q_touch, hp.weight))
        # forearm pronation/supination: half of the wrist's twist about the forearm goes into the elbow
        # (a twist about the elbow->wrist line leaves the wrist where it is)
        forearm_axis = chain.o2_unit.expand(t, 3)
        half_twist = quat_from_axis_angle(forearm_axis, 0.5 * twist_angle(q_wrist, forearm_axis))
        local[:, elbow - 1] = quat_mul(local[:, elbow - 1], half_twist)
        local[:, wrist - 1] = quat_mul(quat_conjugate(half_twist), q_wrist)
    body_pos, body_quat = forward_kinematics(root_pos, q_pelvis, local, off, CLIP_ROBOT.parents)
    return BodyMotion(root_pos, q_pelvis, local, body_pos, body_quat, steps.stance, leg_reach, arm_reach)
