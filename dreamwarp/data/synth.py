# SPDX-License-Identifier: MIT
"""The embedded default data: procedural HOI clips, deterministic from a seed, shipped as code.

Three scenarios with the procedural objects of :mod:`dreamwarp.assets.objects`:

* ``push`` (``sub0_box_000``, ``_002``, ...): walk to a box on the floor, bend, put both palms on its
  near face and push it along the floor while walking, let go, stand up;
* ``carry`` (``sub0_box_001``, ``_003``, ...): walk to the box, squat, palms on its two side faces,
  lift it to waist height, walk (and turn) with it, put it down, let go, stand up;
* ``drag`` (``sub0_chair_000``, ...): walk to a chair from behind, lean, grab the top of the
  backrest and drag the chair backwards (turning) over the floor, let go, stand up.

The subject ``sub0`` is the generic skeleton (:func:`dreamwarp.assets.smplx.generic_offsets`).
Joint-level motion (gait with planted feet, analytic leg and arm IK) goes through forward
kinematics (:mod:`dreamwarp.data.synth_body`), so body poses and DoF columns agree exactly. The
object rests on the floor until both hands hold it, then follows the hands rigidly; contact labels
come from the geometry (:mod:`dreamwarp.data.synth_contact`). Every clip is checked for
plausibility before it is returned (:func:`plausibility_problems`); a draw that fails is redrawn.
Canonical scenes are built facing +x from the origin, then rotated and moved by a seeded transform.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from dreamwarp.assets.kinematics import rotvec_from_local_quat
from dreamwarp.assets.objects import PROCEDURAL_OBJECTS
from dreamwarp.data.clip import HoiClip, clip_from_raw
from dreamwarp.data.synth_body import (
    FPS,
    BodyMotion,
    BodyPlan,
    HandPlan,
    arm_chain,
    build_body,
    posture_shoulders,
    wrist_offset,
)
from dreamwarp.data.synth_contact import (
    CONTACT_DISTANCE,
    FOOT_IDS,
    LEFT_ARM_IDS,
    RIGHT_ARM_IDS,
    body_floor_height,
    body_object_distance,
    contact_labels,
)
from dreamwarp.data.synth_motion import DTYPE, heading_vectors, keyframes, path_from_segments, yaw_quat
from dreamwarp.rotations import quat_apply, quat_mul

SUBJECT = "sub0"
CLIPS_PER_SCENARIO = 2
MAX_ATTEMPTS = 6  # redraws of a scenario's parameters before giving up
PENETRATION_LIMIT = 0.015  # m: deepest allowed overlap of an arm geom with the object
CLEARANCE = CONTACT_DISTANCE  # m: non-arm bodies stay at least this far from the object
FLOOR_CLEARANCE = 0.02  # m: every body but the feet stays this far above the floor


@dataclass
class Scene:
    """A planned clip in the canonical frame: body plan, object trajectory and the hold interval."""

    object_name: str
    body: BodyPlan
    obj_pos: torch.Tensor  # [T, 3]
    obj_yaw: torch.Tensor  # [T]
    hold: tuple[int, int]  # frames [first, last] in which the object may move (both hands on it)


def _sec(s: float) -> int:
    return max(1, round(s * FPS))


def _object_track(xy: torch.Tensor, heading: torch.Tensor, p0: torch.Tensor, yaw0: float, hold: tuple[int, int],
                  rel_keys: list[tuple[int, list[float]]] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Object pose [T, 3], yaw [T]: resting at ``p0`` until ``hold[0]``, then fixed in the pelvis ground frame
    (or moving in it along ``rel_keys``: (frame, [x, y, z]) in the heading frame), resting again after ``hold[1]``."""
    t = heading.shape[0]
    a, b = hold
    fwd, left = heading_vectors(heading)
    ground = torch.cat([xy, torch.zeros(t, 1, dtype=DTYPE)], -1)
    d = p0 - ground[a]
    rel0 = torch.stack([d @ fwd[a], d @ left[a], d[2]])
    rel = keyframes(t, [(a, rel0.tolist())] + (rel_keys or [])) if rel_keys else rel0.expand(t, 3)
    pos = ground + rel[:, :1] * fwd + rel[:, 1:2] * left + rel[:, 2:] * torch.tensor([0.0, 0.0, 1.0], dtype=DTYPE)
    yaw = yaw0 + heading - heading[a]
    pos[:a], yaw[:a] = p0, yaw0
    pos[b + 1 :], yaw[b + 1 :] = pos[b], yaw[b]
    return pos, yaw


def _hand(obj_pos: torch.Tensor, obj_yaw: torch.Tensor, weight: torch.Tensor, point, normal, finger, pole_world: torch.Tensor,
          free_offset: torch.Tensor | None = None, approach: float = 0.06) -> HandPlan:
    """A hand plan whose surface point, normal and finger direction are fixed in the object frame."""
    q = yaw_quat(obj_yaw)
    t = obj_yaw.shape[0]

    def world(v, is_point: bool) -> torch.Tensor:
        w = quat_apply(q, torch.tensor(v, dtype=DTYPE).expand(t, 3))
        return w + obj_pos if is_point else w

    return HandPlan(weight, world(point, True), world(normal, False), world(finger, False), pole_world, free_offset, approach)


def _weight(t: int, reach: tuple[int, int], release: tuple[int, int]) -> torch.Tensor:
    return keyframes(t, [(reach[0], 0.0), (reach[1], 1.0), (release[0], 1.0), (release[1], 0.0)])


# pelvis height (m, lowered where the legs cannot reach), pelvis pitch, spine pitch, neck pitch (rad), pelvis back (m)
Posture = tuple[float, float, float, float, float]


def _posture(t: int, keys: list[tuple[int, Posture]]) -> tuple[torch.Tensor, ...]:
    """(height, pelvis pitch, spine pitch, neck pitch, pelvis back) curves [T] from posture keyframes."""
    k = keyframes(t, [(f, list(v)) for f, v in keys])
    return tuple(k[:, i] for i in range(5))


def _reach(posture: Posture, x: float | None, y: float, z: float | None, normal, finger, ratio: float) -> float:
    """The missing forward distance ``x`` (or height ``z``, the lower solution) of a surface point at lateral ``y``
    (heading frame, path point at the origin, left hand on a surface of outward ``normal``, fingers along
    ``finger``) that puts the wrist at ``ratio`` of the arm's reach from the shoulder in ``posture``."""
    sh = posture_shoulders(*posture)[0]
    w = wrist_offset(0, torch.tensor(normal, dtype=DTYPE), torch.tensor(finger, dtype=DTYPE))
    r = ratio * arm_chain(0).max_reach
    known = (y + w[1] - sh[1]) ** 2 + ((x + w[0] - sh[0]) ** 2 if x is not None else (z + w[2] - sh[2]) ** 2)
    h2 = r * r - float(known)
    if h2 <= 0.0:
        raise ValueError(f"hand target x={x}, y={y:.2f}, z={z} m is out of reach in posture {posture}")
    return float(sh[0] - w[0]) + math.sqrt(h2) if x is None else float(sh[2] - w[2]) - math.sqrt(h2)


UPRIGHT: Posture = (1.0, 0.0, 0.05, 0.0, 0.0)


def push_scene(rng: np.random.Generator) -> Scene:
    """Walk to the box, bend, palms on the near face, push it along the floor, let go, stand up."""
    approach = rng.uniform(0.8, 1.2)
    push = rng.uniform(0.5, 0.8)
    turn = rng.uniform(-0.25, 0.25)
    bend = (rng.uniform(0.6, 0.63), rng.uniform(1.0, 1.1), rng.uniform(0.55, 0.65), -0.9, rng.uniform(0.12, 0.16))
    hand_z, hand_y = rng.uniform(0.11, 0.13), rng.uniform(0.1, 0.13)
    box = PROCEDURAL_OBJECTS["box"]()[0]
    depth, half_h = box.half_extents[1], box.half_extents[2]
    finger = (0.0, 0.0, -1.0)  # fingers down
    gap = _reach(bend, None, hand_y, half_h + hand_z, (-1.0, 0.0, 0.0), finger, rng.uniform(0.92, 0.95))
    segs = [("stand", 0.3), ("walk", approach / 0.7, approach, 0.0, 1), ("stand", 1.4), ("walk", push / 0.3, push, turn, 1),
            ("stand", 1.8)]
    xy, heading, walks = path_from_segments((0.0, 0.0), 0.0, segs, FPS)
    t = heading.shape[0]
    w_end = walks[0][1]
    bent = w_end + _sec(1.0)
    reach = (w_end + _sec(0.1), bent)
    hold = (bent + _sec(0.2), walks[1][1] + 1)
    release = (hold[1] + _sec(0.2), hold[1] + _sec(0.9))
    up = release[1] + _sec(0.5)
    height, pp, sp, neck, back = _posture(t, [(w_end - _sec(0.2), UPRIGHT), (bent, bend), (release[0], bend), (up, UPRIGHT)])
    p0 = torch.tensor([float(xy[w_end, 0]) + gap + depth, float(xy[w_end, 1]), half_h], dtype=DTYPE)
    obj_pos, obj_yaw = _object_track(xy, heading, p0, math.pi / 2, hold)
    wt = _weight(t, reach, release)
    fwd, left = heading_vectors(heading)
    # object frame: +y points back at the human (near face), +x to the human's left
    hands = tuple(
        _hand(obj_pos, obj_yaw, wt, (s * hand_y, depth, hand_z), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), 0.3 * s * left - fwd)
        for s in (1.0, -1.0)
    )
    plan = BodyPlan(xy, heading, walks, height, pp, sp, neck, back, hands, max_step=0.22)
    return Scene("box", plan, obj_pos, obj_yaw, hold)


def carry_scene(rng: np.random.Generator) -> Scene:
    """Walk to the box, squat, palms on its side faces, lift it to waist height, walk and turn, put it down, let go."""
    approach = rng.uniform(0.6, 0.9)
    carry = rng.uniform(0.6, 0.9)
    turn = rng.uniform(-0.7, 0.7)
    squat = (rng.uniform(0.53, 0.57), rng.uniform(1.1, 1.2), rng.uniform(0.6, 0.7), -0.9, rng.uniform(0.12, 0.16))
    hold_pose = (0.92, 0.0, rng.uniform(-0.1, 0.0), 0.2, 0.0)
    box = PROCEDURAL_OBJECTS["box"]()[0]
    half_w, half_h = box.half_extents[0], box.half_extents[2]
    hand_z, hand_d = rng.uniform(0.05, 0.08), rng.uniform(-0.03, 0.03)  # on the face: height, position along it
    finger = (1.0, 0.0, -0.25)  # heading frame: forward, slightly down
    normal = (0.0, 1.0, 0.0)  # left face
    x_floor = _reach(squat, None, half_w, half_h + hand_z, normal, finger, rng.uniform(0.9, 0.93)) - hand_d
    x_carry = rng.uniform(0.32, 0.36)  # box centre ahead of the pelvis: its near face clears the body
    carry_z = _reach(hold_pose, x_carry + hand_d, half_w, None, normal, finger, rng.uniform(0.84, 0.88)) - hand_z
    segs = [("stand", 0.3), ("walk", approach / 0.7, approach, 0.0, 1), ("stand", 2.5),
            ("walk", carry / 0.5 + 0.5 * abs(turn), carry, turn, 1), ("stand", 2.9)]
    xy, heading, walks = path_from_segments((0.0, 0.0), 0.0, segs, FPS)
    t = heading.shape[0]
    w_end, c0, c1 = walks[0][1], walks[1][0], walks[1][1]
    down1 = w_end + _sec(1.0)
    reach = (w_end + _sec(0.2), down1)
    hold = (down1 + _sec(0.2), c1 + _sec(1.3))
    release = (hold[1] + _sec(0.2), hold[1] + _sec(0.9))
    up = release[1] + _sec(0.6)
    keys = [(w_end - _sec(0.2), UPRIGHT), (down1, squat), (hold[0], squat), (c0 - _sec(0.1), hold_pose), (c1, hold_pose),
            (hold[1], squat), (release[1], squat), (up, UPRIGHT)]
    height, pp, sp, neck, back = _posture(t, keys)
    p0 = torch.tensor([float(xy[w_end, 0]) + x_floor, float(xy[w_end, 1]), half_h], dtype=DTYPE)
    lifted = [x_carry, 0.0, carry_z]
    rel_keys = [(c0 - _sec(0.1), lifted), (c1, lifted), (hold[1], [x_floor, 0.0, half_h])]  # put down where it was picked up
    obj_pos, obj_yaw = _object_track(xy, heading, p0, math.pi / 2, hold, rel_keys)
    wt = _weight(t, reach, release)
    fwd, left = heading_vectors(heading)
    up_z = torch.tensor([0.0, 0.0, 1.0], dtype=DTYPE)
    # free hands keep out of the box's sides while squatting next to it
    clear = keyframes(t, [(w_end - _sec(0.2), 0.0), (reach[0], 0.15), (release[1], 0.15), (up, 0.0)])[:, None]
    # object frame: +x to the human's left, +y back at the human; fingers forward = -y
    hands = tuple(
        _hand(obj_pos, obj_yaw, wt, (s * half_w, -hand_d, hand_z), (s, 0.0, 0.0), (0.0, -finger[0], finger[2]),
              0.8 * s * left - up_z, s * clear * left)
        for s in (1.0, -1.0)
    )
    plan = BodyPlan(xy, heading, walks, height, pp, sp, neck, back, hands, max_step=0.35)
    return Scene("box", plan, obj_pos, obj_yaw, hold)


def drag_scene(rng: np.random.Generator) -> Scene:
    """Walk up behind a chair, lean, grab the top of the backrest, drag it backwards while turning, let go."""
    approach = rng.uniform(0.8, 1.2)
    drag = rng.uniform(0.5, 0.8)
    turn = rng.uniform(-0.45, 0.45)
    lean = (rng.uniform(0.82, 0.88), rng.uniform(0.4, 0.5), rng.uniform(0.3, 0.4), -0.5, 0.0)
    chair = PROCEDURAL_OBJECTS["chair"]()
    lo = np.min([np.asarray(p.center) - p.half_extents for p in chair], 0)
    back = max(chair, key=lambda p: p.center[2])  # the backrest, highest part
    back_x, top = back.center[0], back.center[2] + back.half_extents[2]
    hand_y = rng.uniform(0.12, 0.16)
    finger = (1.0, 0.0, -0.2)
    x_back = _reach(lean, None, hand_y, top - lo[2], (0.0, 0.0, 1.0), finger, rng.uniform(0.9, 0.94))
    segs = [("stand", 0.3), ("walk", approach / 0.7, approach, 0.0, 1), ("stand", 1.2),
            ("walk", drag / 0.35 + 0.5 * abs(turn), drag, turn, -1), ("stand", 1.6)]
    xy, heading, walks = path_from_segments((0.0, 0.0), 0.0, segs, FPS)
    t = heading.shape[0]
    w_end = walks[0][1]
    leaned = w_end + _sec(0.9)
    reach = (w_end + _sec(0.1), leaned)
    hold = (leaned + _sec(0.2), walks[1][1] + 1)
    release = (hold[1] + _sec(0.2), hold[1] + _sec(0.9))
    up = release[1] + _sec(0.4)
    height, pp, sp, neck, back = _posture(t, [(w_end - _sec(0.2), UPRIGHT), (leaned, lean), (release[0], lean), (up, UPRIGHT)])
    p0 = torch.tensor([float(xy[w_end, 0]) + x_back - back_x, float(xy[w_end, 1]), -float(lo[2])], dtype=DTYPE)
    obj_pos, obj_yaw = _object_track(xy, heading, p0, 0.0, hold)
    wt = _weight(t, reach, release)
    fwd, left = heading_vectors(heading)
    hands = tuple(
        _hand(obj_pos, obj_yaw, wt, (back_x, s * hand_y, top), (0.0, 0.0, 1.0), finger, s * left - 0.5 * fwd, approach=0.2)
        for s in (1.0, -1.0)
    )
    plan = BodyPlan(xy, heading, walks, height, pp, sp, neck, back, hands, max_step=0.3)
    return Scene("chair", plan, obj_pos, obj_yaw, hold)


SCENARIOS: dict[str, tuple[str, Callable[[np.random.Generator], Scene]]] = {
    "push": ("box", push_scene),
    "carry": ("box", carry_scene),
    "drag": ("chair", drag_scene),
}


def body_object_distances(motion: BodyMotion, scene: Scene) -> torch.Tensor:
    """Signed body-object distances [T, 52] (m) of a built scene."""
    boxes = PROCEDURAL_OBJECTS[scene.object_name]()
    return body_object_distance(motion.body_pos, motion.body_quat, scene.obj_pos, yaw_quat(scene.obj_yaw), boxes)


def plausibility_problems(motion: BodyMotion, scene: Scene, dist: torch.Tensor, obj_contact: torch.Tensor) -> list[str]:
    """What makes a built clip implausible (empty when fine)."""
    problems = []
    a, b = scene.hold
    if bool((motion.leg_reach > 0.999).any()):
        problems.append(f"legs out of reach in {int((motion.leg_reach > 0.999).any(1).sum())} frames")
    low = body_floor_height(motion.body_pos, motion.body_quat)
    low[:, list(FOOT_IDS)] = float("inf")
    if float(low.min()) < FLOOR_CLEARANCE:
        f, j = divmod(int(low.argmin()), low.shape[1])
        problems.append(f"body {j} {float(low[f, j]):.3f} m above the floor at frame {f}")
    held = torch.stack([h.weight for h in scene.body.hands], -1) > 0.999
    short = (motion.arm_reach > 0.999) & held
    if bool(short.any()):
        problems.append(f"hands out of reach while on the object in {int(short.any(1).sum())} frames")
    arm_ids = list(LEFT_ARM_IDS + RIGHT_ARM_IDS)
    other = [i for i in range(dist.shape[1]) if i not in arm_ids]
    if float(dist[:, other].min()) < CLEARANCE:
        f, j = divmod(int(dist[:, other].argmin()), len(other))
        problems.append(f"body {other[j]} within {float(dist[f, other[j]]):.3f} m of the object at frame {f}")
    if float(dist.min()) < -PENETRATION_LIMIT:
        f, j = divmod(int(dist.argmin()), dist.shape[1])
        problems.append(f"body {j} penetrates the object by {-float(dist[f, j]):.3f} m at frame {f}")
    for ids, name in ((LEFT_ARM_IDS, "left"), (RIGHT_ARM_IDS, "right")):
        touching = (dist[a : b + 1, list(ids)] < CONTACT_DISTANCE).any(1)
        if not bool(touching.all()):
            problems.append(f"{name} hand not on the object in {int((~touching).sum())} frames of the hold")
    if not bool((obj_contact[max(a - 1, 0) : b + 2] == 1).all()):
        problems.append("object contact flag not set around the hold")
    return problems


def continuous_quat(q: torch.Tensor) -> torch.Tensor:
    """The same rotations [T, ..., 4] with signs flipped so consecutive frames lie in one hemisphere."""
    dots = (q[1:] * q[:-1]).sum(-1)
    flips = torch.cat([torch.ones_like(dots[:1]), torch.where(dots < 0, -1.0, 1.0).to(q.dtype)])
    return q * torch.cumprod(flips, 0)[..., None]


def _global_transform(rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    yaw = torch.tensor([rng.uniform(-math.pi, math.pi)], dtype=DTYPE)
    shift = torch.tensor([rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), 0.0], dtype=DTYPE)
    return yaw_quat(yaw)[0], shift


def build_clip(name: str, scene: Scene, rng: np.random.Generator) -> tuple[HoiClip | None, list[str]]:
    """Build, label, check and place one scene; (clip, []) or (None, problems)."""
    motion = build_body(scene.body)
    dist = body_object_distances(motion, scene)
    contact, obj_contact = contact_labels(dist)
    problems = plausibility_problems(motion, scene, dist, obj_contact)
    if problems:
        return None, problems
    g, shift = _global_transform(rng)
    t = motion.root_pos.shape[0]
    gq = g.expand(t, 4)

    def place(p: torch.Tensor) -> torch.Tensor:
        return quat_apply(g.expand(p.shape[:-1] + (4,)), p) + shift

    f32 = torch.float32
    clip = HoiClip(
        name=name,
        subject=SUBJECT,
        object_name=scene.object_name,
        root_pos=place(motion.root_pos).to(f32),
        root_quat=continuous_quat(quat_mul(gq, motion.root_quat)).to(f32),
        dof_rotvec=rotvec_from_local_quat(motion.local_quat).to(f32),
        body_pos=place(motion.body_pos).to(f32),
        body_quat=continuous_quat(quat_mul(g.expand(t, 52, 4), motion.body_quat)).to(f32),
        obj_pos=place(scene.obj_pos).to(f32),
        obj_quat=continuous_quat(quat_mul(gq, yaw_quat(scene.obj_yaw))).to(f32),
        obj_contact=obj_contact.to(f32),
        contact=contact.to(f32),
        fps=FPS,
    )
    # the same validation (and float32 quaternion normalisation) as a clip read from a file
    return clip_from_raw(clip.to_tensor(), name, subject=SUBJECT, object_name=scene.object_name), []


def scenario_clip(scenario: str, index: int, seed: int = 0) -> HoiClip:
    """Clip ``index`` of one scenario for ``seed`` (deterministic), named ``sub0_<object>_<NNN>``."""
    obj, make = SCENARIOS[scenario]
    same_object = [s for s, (o, _) in SCENARIOS.items() if o == obj]
    number = index * len(same_object) + same_object.index(scenario)
    name = f"{SUBJECT}_{obj}_{number:03d}"
    problems: list[str] = []
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([seed, list(SCENARIOS).index(scenario), index, attempt])
        try:
            clip, problems = build_clip(name, make(rng), rng)
        except ValueError as e:  # a draw whose hand or foot targets are out of reach
            clip, problems = None, [str(e)]
        if clip is not None:
            return clip
    raise RuntimeError(f"synthetic clip {name} (seed {seed}): no plausible draw in {MAX_ATTEMPTS} attempts; "
                       f"last: {'; '.join(problems)}")


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """Run torch on one intra-op thread: the synthesis is thousands of tiny ops, for which thread
    hand-offs cost more than they save (10x slower on a busy 2-core machine)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


@functools.lru_cache(maxsize=8)
def _default_clips(seed: int) -> tuple[HoiClip, ...]:
    with _one_thread():
        clips = [scenario_clip(s, i, seed) for s in SCENARIOS for i in range(CLIPS_PER_SCENARIO)]
    return tuple(sorted(clips, key=lambda c: c.name))


def default_clips(seed: int = 0) -> list[HoiClip]:
    """The embedded default clips for ``seed`` (cached; each call returns fresh copies of the tensors)."""
    return [replace(c, **{k: v.clone() for k, v in vars(c).items() if isinstance(v, torch.Tensor)})
            for c in _default_clips(seed)]


def write_default_clips(out: str | Path, seed: int = 0) -> list[Path]:
    """Write the default clips as ``<out>/sub0_<object>_<NNN>.pt``; returns the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for c in default_clips(seed):
        p = out / f"{c.name}.pt"
        c.save(p)
        paths.append(p)
    return paths
