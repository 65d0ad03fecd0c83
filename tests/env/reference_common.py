# SPDX-License-Identifier: MIT
"""The robot-independent part of the independent float64 numpy models of the InterMimic task (docs/task.md: teacher
and student observations, reward, terminations; docs/world_model.md#heads), shared by hoi_reference.py (SMPL-X) and
g1_reference.py (the G1), which state only their body sets and their reference frames.

Written from the reference document, not from ``dreamwarp.tasks``: its own quaternion algebra, nearest-point search,
contact-force sums, reward, terminations and observation layouts. Inputs are the raw simulator state of one control
step (one env: a dict of float64 arrays), the reference frame and the object's surface points. Conventions taken from
the project (README / module docstrings): quaternions xyzw; body velocities are those of the body origins; reference
velocities are backward differences at the clip rate with frame 0 at rest, angular ones ``log(q_t q_{t-1}^-1) * fps``
in the world frame (motion_library); the reference IG is taken in the reference root's heading frame
(teacher_observation's quirk note); the object contact flag is the net force from the robot on the object
(HoiEnv.sim_state); rotation angles lie in [0, pi] (rewards' deliberate fix).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

FPS = 30.0
CONTACT_THRESHOLD = 0.1


class BodySets(Protocol):
    """What a robot's reference states: its body index sets and the two task rules that differ per robot."""

    @property
    def key(self) -> np.ndarray: ...  # [K] tracked bodies (reward, terminations, goal, teacher key terms)

    @property
    def contact(self) -> np.ndarray: ...  # [C] the teacher's contact bodies

    @property
    def left(self) -> np.ndarray: ...  # left hand bodies

    @property
    def right(self) -> np.ndarray: ...

    @property
    def no_hand(self) -> np.ndarray: ...  # the teacher's rotation / angular-velocity bodies

    @property
    def rotation(self) -> np.ndarray: ...  # the bodies the rotation reward averages over

    @property
    def ankle_quirk(self) -> np.ndarray: ...  # r_p weight 1 (docs/task.md#reward quirk)

    @property
    def other_contact(self) -> np.ndarray: ...  # the "other" contact bodies (docs/task.md#reward quirk)

    @property
    def clamp(self) -> bool: ...  # every reward factor clamped to [0, 1]

    @property
    def fall_height(self) -> float | None: ...  # None: the termination config's


# ------------------------------------------------------------------ quaternions (xyzw), float64
def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], -1)


def qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v by unit q through the rotation matrix (broadcasting over leading dims)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    m = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)
    m = m.reshape(m.shape[:-1] + (3, 3))
    return np.einsum("...ij,...j->...i", m, v)


def qnormalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def heading_inverse(q: np.ndarray) -> np.ndarray:
    """Yaw-only inverse: rotation about z by minus the heading of q's x axis."""
    fx = qrot(q, np.array([1.0, 0.0, 0.0]))
    yaw = np.arctan2(fx[..., 1], fx[..., 0])
    zero = np.zeros_like(yaw)
    return np.stack([zero, zero, np.sin(-yaw / 2), np.cos(-yaw / 2)], -1)


def tan_norm(q: np.ndarray) -> np.ndarray:
    return np.concatenate([qrot(q, np.array([1.0, 0.0, 0.0])), qrot(q, np.array([0.0, 0.0, 1.0]))], -1)


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, pi]."""
    q = qnormalize(q)
    return 2 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), np.abs(q[..., 3]))


def log_map(q: np.ndarray) -> np.ndarray:
    """Rotation vector of the shortest rotation."""
    q = np.where(q[..., 3:] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1, keepdims=True)
    a = 2 * np.arctan2(s, q[..., 3:])
    return q[..., :3] * np.where(s > 1e-12, a / np.maximum(s, 1e-300), 2.0)


# ------------------------------------------------------------------ reference velocities
def clip_arrays(clip) -> dict[str, np.ndarray]:
    """A clip's per-frame arrays, float64 ([L, ...] each)."""
    return {k: getattr(clip, k).double().numpy() for k in ("root_pos", "root_quat", "body_pos", "body_quat", "obj_pos",
                                                            "obj_quat", "contact", "obj_contact")}


def lin_vel(x: np.ndarray, f: int) -> np.ndarray:
    """Backward difference of positions [L, ..., 3] at frame f (0 at frame 0)."""
    return (x[f] - x[f - 1]) * FPS if f > 0 else np.zeros_like(x[f])


def ang_vel(q: np.ndarray, f: int) -> np.ndarray:
    """World-frame angular velocity ``log(q_f q_{f-1}^-1) * fps`` of rotations [L, ..., 4] (0 at frame 0)."""
    return log_map(qmul(q[f], qconj(q[f - 1]))) * FPS if f > 0 else np.zeros(q.shape[1:-1] + (3,))


# ------------------------------------------------------------------ contacts and the interaction graph
def contact_forces(shape0, shape1, force0, shape_body, robot_body_of, object_body_of, n: int, num_bodies: int):
    """Net contact force on each robot body [n, B, 3] and on each object from the robot [n, 3].

    ``force0`` [C, 3] is the force on shape0 (the negative acts on shape1); ``robot_body_of`` maps a global body to
    (world, body) or None; ``object_body_of`` a global body to its world or None.
    """
    body = np.zeros((n, num_bodies, 3))
    obj_from_robot = np.zeros((n, 3))
    for s0, s1, f in zip(shape0, shape1, force0):
        if s0 < 0 or s1 < 0:
            continue
        b0, b1 = shape_body[s0], shape_body[s1]
        for b, other, sign in ((b0, b1, 1.0), (b1, b0, -1.0)):
            h = robot_body_of(b)
            if h is not None:
                body[h[0], h[1]] += sign * f
            w = object_body_of(b)
            if w is not None and robot_body_of(other) is not None:
                obj_from_robot[w] += sign * f
    return body, obj_from_robot


def flag(force: np.ndarray, threshold: float = CONTACT_THRESHOLD) -> np.ndarray:
    """InterMimic's contact test: any |force component| > 0.1 N."""
    return (np.abs(force) > threshold).any(-1).astype(np.float64)


def place(points: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Object-frame points [P, 3] at a pose -> [P, 3]."""
    return pos + qrot(quat[None], points)


def nearest_vectors(body_pos: np.ndarray, pts_world: np.ndarray) -> np.ndarray:
    """IG: body - its nearest object point, [B, 3] x [P, 3] -> [B, 3]."""
    d = body_pos[:, None, :] - pts_world[None]
    return d[np.arange(len(body_pos)), np.linalg.norm(d, axis=-1).argmin(-1)]


def ig_transform(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / (n + 1e-6) * np.exp(-5 * n)


# ------------------------------------------------------------------ one env, one step
def reward(sim, ref, prev, ig_ref_w, pts_sim, pts_ref, since_start: int, sets: BodySets) -> dict[str, float]:
    """D.3 for one env: the factors (clamped to [0, 1] where ``sets.clamp``) and their products, ``total``."""
    key = sets.key
    t: dict[str, float] = {}
    w_b = np.exp(-5 * np.linalg.norm(ig_ref_w, axis=-1))  # [B]
    w_hp = w_b.copy()
    w_hp[sets.ankle_quirk] = 1.0
    dp2 = ((ref["body_pos"][key] - sim["body_pos"][key]) ** 2).sum(-1)
    t["p"] = np.exp(-30 * np.mean(dp2 * w_hp[key]))
    rb = sets.rotation
    t["r"] = np.exp(-2.5 * np.mean(angle(qmul(qconj(ref["body_quat"][rb]), sim["body_quat"][rb])) * (1 - w_b[rb])))
    t["pv"] = t["rv"] = t["orv"] = 1.0  # weights 0
    warm = 1.0 if since_start > 2 else 0.0
    acc = (sim["joint_qd"] - prev["joint_qd"]) * FPS * warm
    t["energy_h"] = np.exp(-2e-5 * np.mean(acc**2))

    def local(s):
        h = heading_inverse(s["root_quat"])
        rel = np.r_[s["obj_pos"][:2] - s["root_pos"][:2], s["obj_pos"][2]]
        return qrot(h, rel), qmul(h, s["obj_quat"])

    (lp_s, lq_s), (lp_r, lq_r) = local(sim), local(ref)
    t["op"] = np.exp(-5 * np.mean((lp_r - lp_s) ** 2))
    t["or"] = np.exp(-0.1 * angle(qmul(qconj(lq_r), lq_s)))
    t["opv"] = np.exp(-0.1 * np.mean((ref["obj_lin_vel"] - sim["obj_lin_vel"]) ** 2))
    lin = (sim["obj_lin_vel"] - prev["obj_lin_vel"]) * FPS * warm
    ang = (sim["obj_ang_vel"] - prev["obj_ang_vel"]) * FPS * warm
    t["energy_o"] = np.exp(-2e-5 * np.mean(lin**2)) * np.exp(-2e-5 * np.mean(ang**2))

    ig = sim["body_pos"][key][:, None] - pts_sim[None]  # [K, P, 3]
    ig_r = ref["body_pos"][key][:, None] - pts_ref[None]
    w1 = 1 / np.maximum((ig**2).sum(-1), 0.01)
    w2 = 1 / np.maximum((ig_r**2).sum(-1), 0.01)
    e = 0.5 * np.sum(((ig - ig_r) ** 2).sum(-1) * (w1 / w1.sum() + w2 / w2.sum()))
    t["ig"] = np.exp(-5 * e)

    c_sim, c_ref = sim["contact"], ref["contact"]
    hand = 1.0
    for ids in (sets.left, sets.right):
        if (c_ref[ids] > 0.1).any():
            hand *= 0.5 * (1 + np.exp(-5 * np.mean(np.abs(c_sim[ids] - 1))))
    t["cg_hand"] = hand
    o = sets.other_contact
    t["cg_other"] = np.exp(-5 * np.mean(np.abs(c_sim[o] - c_ref[o]) * (c_ref[o] > 0.1)))
    t["cg_all"] = np.exp(-3 * np.mean(np.abs((np.abs(c_sim) < 0.1) + c_ref) * (c_ref < -0.1)))
    t["energy_c"] = np.exp(-1e-9 * np.abs(sim["force"]).sum() ** 2)
    if sets.clamp:
        t = {k: float(np.clip(v, 0.0, 1.0)) for k, v in t.items()}
    t["b"] = t["p"] * t["r"] * t["energy_h"]
    t["o"] = t["op"] * t["or"] * t["opv"] * t["energy_o"]
    t["cg"] = t["cg_hand"] * t["cg_other"] * t["cg_all"] * t["energy_c"]
    t["total"] = t["b"] * t["o"] * t["ig"] * t["cg"]
    return t


def hand_lost(sim_contact: np.ndarray, ref_contact: np.ndarray, sets: BodySets) -> np.ndarray:
    """[2] bool: the reference hand touches and the simulated one does not."""
    return np.array([(ref_contact[h] > 0.1).any() and not (sim_contact[h] > 0.1).any() for h in (sets.left, sets.right)])


def failures(sim, ref, pts_sim, pts_ref, progress: int, start: int, hand_exceeded: bool, cfg, sets: BodySets) -> dict:
    """D.4 failures for one env (every check on; thresholds from ``cfg``, the fall height the robot's if it has one)."""
    key = sets.key
    checked = progress > start + 1
    fall = cfg.termination_height if sets.fall_height is None else sets.fall_height
    kb = np.mean(np.linalg.norm(sim["body_pos"][key] - ref["body_pos"][key], axis=-1))
    ob = np.mean(np.linalg.norm(pts_sim - pts_ref, axis=-1))
    ig, ig_r = sim["body_pos"][key][:, None] - pts_sim[None], ref["body_pos"][key][:, None] - pts_ref[None]
    d = np.linalg.norm(ig - ig_r, axis=-1)
    r_ref = np.max(d / np.maximum(np.linalg.norm(ig_r, axis=-1), 0.5))
    r_sim = np.max(d / np.maximum(np.linalg.norm(ig, axis=-1), 0.5))
    return {"fall": bool(sim["root_pos"][2] < fall and progress > 1),
            "key_body": bool(kb > cfg.key_body_error and checked),
            "object": bool(ob > cfg.object_error and checked),
            "ig": bool((r_ref > 2.0 or r_sim > 2.0) and checked),
            "hand_contact": bool(hand_exceeded and checked),
            "_errors": (kb, ob, r_ref, r_sim)}


def teacher_iteration(sim, ref, ig_sim_w, ig_ref_w, sets: BodySets) -> dict[str, np.ndarray]:
    """One D.2 iteration as named components, in the document's order."""
    key, con, nh = sets.key, sets.contact, sets.no_hand
    root, rq = sim["body_pos"][0], sim["body_quat"][0]
    h = heading_inverse(rq)
    hq = h[None]
    hr = heading_inverse(ref["body_quat"][0])[None]

    def conj_diff(q_ref, q_sim):  # h (ref^-1 sim) h^-1
        return qmul(qmul(np.broadcast_to(hq, q_sim.shape), qnormalize(qmul(qconj(q_ref), q_sim))),
                    np.broadcast_to(qconj(hq), q_sim.shape))

    sim_ig = ig_transform(qrot(hq, ig_sim_w))
    ref_ig = ig_transform(qrot(hr, ig_ref_w[key]))
    c, rc = sim["contact"][con], ref["contact"][con]
    return {
        "1 root height": sim["body_pos"][0, 2:3],
        "2 body pos": qrot(hq, sim["body_pos"] - root)[1:].ravel(),
        "3 body rot": tan_norm(qmul(np.broadcast_to(hq, sim["body_quat"].shape), sim["body_quat"])).ravel(),
        "4 body vel": qrot(hq, sim["body_lin_vel"]).ravel(),
        "5 body ang vel": qrot(hq, sim["body_ang_vel"]).ravel(),
        "6 contact": c,
        "7 d key pos": qrot(hq, ref["body_pos"][key] - sim["body_pos"][key]).ravel(),
        "8 d rot": tan_norm(conj_diff(ref["body_quat"][nh], sim["body_quat"][nh])).ravel(),
        "9 d contact": rc * ((rc + 1) / 2 - c),
        "10 key pos (sim)": qrot(hq, sim["body_pos"][key] - root).ravel(),
        "11 ref rot": tan_norm(qmul(np.broadcast_to(hq, (len(nh), 4)), ref["body_quat"][nh])).ravel(),
        "12 d key vel": qrot(hq, ref["body_lin_vel"][key] - sim["body_lin_vel"][key]).ravel(),
        "13 d ang vel": qrot(hq, ref["body_ang_vel"][nh] - sim["body_ang_vel"][nh]).ravel(),
        "14 obj vel": np.r_[qrot(h, sim["obj_lin_vel"]), qrot(h, sim["obj_ang_vel"])],
        "15 d obj pose": np.r_[qrot(h, ref["obj_pos"] - sim["obj_pos"]),
                              tan_norm(conj_diff(ref["obj_quat"][None], sim["obj_quat"][None]))[0]],
        "16 d obj vel": np.r_[qrot(h, ref["obj_lin_vel"] - sim["obj_lin_vel"]), qrot(h, ref["obj_ang_vel"] - sim["obj_ang_vel"])],
        "17 ig": sim_ig.ravel(),
        "18 d key ig": (ref_ig - sim_ig[key]).ravel(),
    }


def goal(sim, refs, sets: BodySets) -> np.ndarray:
    """E.2 studentRefGoal on the tracked bodies: 3 + 4 + 3K + 3 + 4 values per horizon, clamped to +-10."""
    h = heading_inverse(sim["root_quat"])
    parts = []
    for r in refs:
        parts += [qrot(h, r["root_pos"] - sim["root_pos"]), qmul(h, r["root_quat"]),
                  qrot(h[None], r["body_pos"][sets.key] - sim["root_pos"]).ravel(), qrot(h, r["obj_pos"] - sim["root_pos"]),
                  qmul(h, r["obj_quat"])]
    return np.clip(np.concatenate(parts), -10, 10)


def proprio(sim) -> np.ndarray:
    """E.2 with the privileged parts removed, world frame: 3 + 4 + 2D + 13B + B values (1041 on SMPL-X)."""
    return np.concatenate([sim["root_pos"], sim["root_quat"], sim["joint_q"], sim["joint_qd"], sim["body_pos"].ravel(),
                           sim["body_quat"].ravel(), sim["body_lin_vel"].ravel(), sim["body_ang_vel"].ravel(), sim["contact"]])


def privileged(sim, ig_sim_w) -> np.ndarray:
    """G.2 head target: object state 13 (world), the B bodies' IG in the heading frame, object contact 1."""
    h = heading_inverse(sim["root_quat"])
    return np.concatenate([sim["obj_pos"], sim["obj_quat"], sim["obj_lin_vel"], sim["obj_ang_vel"],
                           qrot(h[None], ig_sim_w).ravel(), [sim["obj_contact"]]])
