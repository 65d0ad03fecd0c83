# SPDX-License-Identifier: MIT
"""An independent float64 numpy model of the InterMimic task on the G1 (docs/task.md: reward, terminations,
teacher and student observations; docs/task.md#the-g1-and-its-retargeting, docs/sources.md#g1).

The SMPL-X model (hoi_reference.py) gives the quaternion algebra, the nearest-point search and the IG transform;
this module writes the task again for a robot whose body sets are looked up here by link name, not taken from
``dreamwarp``: the 20 tracked links (InterMimic's G1 ``keyBodies`` in its order, following the SMPL-X bodies
``keyIndex``), which are also its contact bodies; the hands (links named ``left_/right_`` + ``wrist``/``hand``);
the no-hand bodies (all the others); the feet (the ankle roll links). Each untracked link follows the clip body of
its nearest tracked ancestor in the URDF (else the clip's root). The reference (G1 section and the motion library's
docstring): every xy (root, bodies, object) x 0.75, the root at the robot's standing height, rotations and contact
labels of the followed clip bodies (labels kept on the contact bodies only), velocities the backward differences of
those reference poses at the clip rate. The G1 clamps every reward factor to [0, 1]; its rotation reward averages
over the tracked bodies; it falls below 0.15 m. The SMPL-X quirks (docs/task.md#reward) touch the same bodies
as on SMPL-X (docs/task.md#the-g1-and-its-retargeting): the r_p weight 1 goes to the links standing for L_Knee,
L_Ankle, R_Knee, R_Ankle (SMPL-X 2, 3, 6, 7) and "other" contact averages over those standing for SMPL-X bodies
0-16 (Pelvis to L_Elbow), hands left out; a link stands for the SMPL-X body its keyIndex names, the pelvis for
the Pelvis.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from hoi_reference import (
    FPS,
    angle,
    heading_inverse,
    ig_transform,
    log_map,
    qconj,
    qmul,
    qnormalize,
    qrot,
    tan_norm,
)

# InterMimic omomo_g1_29dof_with_hand.yaml keyBodies and keyIndex (docs/sources.md#g1): left leg, right leg, torso,
# head sensor, left arm to the finger tips, right arm
KEY_LINKS = ("left_hip_yaw_link", "left_knee_link", "left_ankle_roll_link", "right_hip_yaw_link", "right_knee_link",
             "right_ankle_roll_link", "torso_link", "mid360_link", "left_shoulder_yaw_link", "left_elbow_link",
             "left_wrist_yaw_link", "left_hand_index_tip_link", "left_hand_middle_tip_link", "left_hand_thumb_tip_link",
             "right_shoulder_yaw_link", "right_elbow_link", "right_wrist_yaw_link", "right_hand_index_tip_link",
             "right_hand_middle_tip_link", "right_hand_thumb_tip_link")
KEY_INDEX = (1, 2, 3, 5, 6, 7, 9, 13, 15, 16, 17, 20, 23, 32, 34, 35, 36, 39, 42, 51)
SCALE = np.array([0.75, 0.75, 1.0])
# docs/task.md#reward: the SMPL-X bodies of the two quirks (InterMimic's key-list positions 2, 3, 6, 7 of the feet,
# and range(31) minus the hands 17-32, 36-51, both used as SMPL-X body indices)
ANKLE_QUIRK_SMPLX = (2, 3, 6, 7)  # L_Knee, L_Ankle, R_Knee, R_Ankle
OTHER_QUIRK_SMPLX = tuple(range(17))  # Pelvis, L_Hip .. R_Toe, Torso .. Head, L_Thorax, L_Shoulder, L_Elbow
FALL_HEIGHT = 0.15
CONTACT_THRESHOLD = 0.1


@dataclass(frozen=True)
class G1Sets:
    """Body index sets of a G1 whose bodies are ``names`` (the simulator's order)."""

    names: tuple[str, ...]
    key: np.ndarray  # [K] tracked = contact bodies, in KEY_LINKS order
    left: np.ndarray  # hand bodies
    right: np.ndarray
    no_hand: np.ndarray
    feet: np.ndarray
    follow: np.ndarray  # [B] the clip body each body follows

    @property
    def num_bodies(self) -> int:
        return len(self.names)

    def standing_for(self, smplx: tuple[int, ...]) -> np.ndarray:
        """The G1 bodies standing for these SMPL-X bodies, ascending: the tracked links whose keyIndex is one of
        them, and the pelvis for the Pelvis (0)."""
        links = [n for n, i in zip(KEY_LINKS, KEY_INDEX) if i in smplx] + (["pelvis"] if 0 in smplx else [])
        return np.array(sorted(self.names.index(n) for n in links))

    @property
    def ankle_quirk(self) -> np.ndarray:
        """r_p weight 1: the links standing for L_Knee, L_Ankle, R_Knee, R_Ankle (docs/task.md#reward quirk)."""
        return self.standing_for(ANKLE_QUIRK_SMPLX)

    @property
    def other_contact(self) -> np.ndarray:
        """The "other" contact bodies: those standing for SMPL-X 0-16, hands left out (docs/task.md#reward quirk)."""
        hands = set(self.left.tolist()) | set(self.right.tolist())
        return np.array([i for i in self.standing_for(OTHER_QUIRK_SMPLX) if i not in hands])


def g1_sets(names, urdf) -> G1Sets:
    """The sets by link name; ``follow`` from the URDF's parent links."""
    names = tuple(names)
    idx = {n: i for i, n in enumerate(names)}
    parent = {j.find("child").get("link"): j.find("parent").get("link") for j in ET.parse(urdf).getroot().findall("joint")}
    tracked = dict(zip(KEY_LINKS, KEY_INDEX))
    follow = []
    for n in names:
        a = n
        while a not in tracked and a in parent:
            a = parent[a]
        follow.append(tracked.get(a, 0))
    side = lambda s: np.array([i for i, n in enumerate(names) if n.startswith((f"{s}_wrist", f"{s}_hand"))])
    left, right = side("left"), side("right")
    hands = set(left.tolist()) | set(right.tolist())
    return G1Sets(names, np.array([idx[n] for n in KEY_LINKS]), left, right,
                  np.array([i for i in range(len(names)) if i not in hands]),
                  np.array([idx["left_ankle_roll_link"], idx["right_ankle_roll_link"]]), np.array(follow))


# ------------------------------------------------------------------ the robot's reference from a clip
def clip_frame(clip, f: int, sets: G1Sets, root_height: float) -> dict[str, np.ndarray]:
    """The G1's reference at clip frame f (clamped to the clip), float64."""
    L = clip.num_frames
    f = min(max(f, 0), L - 1)
    g = {k: getattr(clip, k).double().numpy() for k in ("root_pos", "root_quat", "body_pos", "body_quat", "obj_pos",
                                                         "obj_quat", "contact", "obj_contact")}
    root = g["root_pos"] * SCALE
    root[:, 2] = root_height
    body_pos, body_quat = g["body_pos"][:, sets.follow] * SCALE, g["body_quat"][:, sets.follow]
    obj_pos = g["obj_pos"] * SCALE
    contact = np.zeros((L, sets.num_bodies))
    contact[:, sets.key] = g["contact"][:, sets.follow[sets.key]]

    def lin(x):
        return (x[f] - x[f - 1]) * FPS if f > 0 else np.zeros_like(x[f])

    def ang(q):
        return log_map(qmul(q[f], qconj(q[f - 1]))) * FPS if f > 0 else np.zeros(q.shape[1:-1] + (3,))

    return {"root_pos": root[f], "root_quat": g["root_quat"][f], "body_pos": body_pos[f], "body_quat": body_quat[f],
            "obj_pos": obj_pos[f], "obj_quat": g["obj_quat"][f], "contact": contact[f], "obj_contact": g["obj_contact"][f],
            "body_lin_vel": lin(body_pos), "body_ang_vel": ang(body_quat), "obj_lin_vel": lin(obj_pos),
            "obj_ang_vel": ang(g["obj_quat"])}


# ------------------------------------------------------------------ contacts
def contact_forces(shape0, shape1, force0, shape_body, robot_body_of, object_body_of, n: int, num_bodies: int):
    """Net contact force on each robot body [n, B, 3] and on each object from the robot [n, 3] (``force0`` [C, 3]
    acts on shape0, its negative on shape1; ``robot_body_of`` a global body -> (world, body) or None)."""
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


# ------------------------------------------------------------------ one env, one step
def reward(sim, ref, prev, ig_ref_w, pts_sim, pts_ref, since_start: int, sets: G1Sets) -> dict[str, float]:
    """D.3 on the G1 for one env: every factor clamped to [0, 1], then the products."""
    key = sets.key
    t: dict[str, float] = {}
    w_b = np.exp(-5 * np.linalg.norm(ig_ref_w, axis=-1))  # [B]
    w_hp = w_b.copy()
    w_hp[sets.ankle_quirk] = 1.0
    dp2 = ((ref["body_pos"][key] - sim["body_pos"][key]) ** 2).sum(-1)
    t["p"] = np.exp(-30 * np.mean(dp2 * w_hp[key]))
    rot = angle(qmul(qconj(ref["body_quat"][key]), sim["body_quat"][key]))
    t["r"] = np.exp(-2.5 * np.mean(rot * (1 - w_b[key])))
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
    t = {k: float(np.clip(v, 0.0, 1.0)) for k, v in t.items()}
    t["b"] = t["p"] * t["r"] * t["energy_h"]
    t["o"] = t["op"] * t["or"] * t["opv"] * t["energy_o"]
    t["cg"] = t["cg_hand"] * t["cg_other"] * t["cg_all"] * t["energy_c"]
    t["total"] = t["b"] * t["o"] * t["ig"] * t["cg"]
    return t


def hand_lost(sim_contact: np.ndarray, ref_contact: np.ndarray, sets: G1Sets) -> np.ndarray:
    """[2] bool: the reference hand touches and the simulated one does not."""
    return np.array([(ref_contact[h] > 0.1).any() and not (sim_contact[h] > 0.1).any() for h in (sets.left, sets.right)])


def failures(sim, ref, pts_sim, pts_ref, progress: int, start: int, hand_exceeded: bool, cfg, sets: G1Sets) -> dict:
    """D.4 failures for one env (thresholds from ``cfg`` but the G1's fall height, FALL_HEIGHT)."""
    key = sets.key
    checked = progress > start + 1
    kb = np.mean(np.linalg.norm(sim["body_pos"][key] - ref["body_pos"][key], axis=-1))
    ob = np.mean(np.linalg.norm(pts_sim - pts_ref, axis=-1))
    ig, ig_r = sim["body_pos"][key][:, None] - pts_sim[None], ref["body_pos"][key][:, None] - pts_ref[None]
    d = np.linalg.norm(ig - ig_r, axis=-1)
    r_ref = np.max(d / np.maximum(np.linalg.norm(ig_r, axis=-1), 0.5))
    r_sim = np.max(d / np.maximum(np.linalg.norm(ig, axis=-1), 0.5))
    return {"fall": bool(sim["root_pos"][2] < FALL_HEIGHT and progress > 1),
            "key_body": bool(kb > cfg.key_body_error and checked),
            "object": bool(ob > cfg.object_error and checked),
            "ig": bool((r_ref > 2.0 or r_sim > 2.0) and checked),
            "hand_contact": bool(hand_exceeded and checked),
            "_errors": (kb, ob, r_ref, r_sim)}


def teacher_iteration(sim, ref, ig_sim_w, ig_ref_w, sets: G1Sets) -> dict[str, np.ndarray]:
    """One D.2 iteration on the robot's body sets (key = contact bodies), in the document's order."""
    key, con, nh = sets.key, sets.key, sets.no_hand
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


def goal(sim, refs, sets: G1Sets) -> np.ndarray:
    """E.2 studentRefGoal on the tracked bodies: 3 + 4 + 3K + 3 + 4 values per horizon, clamped to +-10."""
    h = heading_inverse(sim["root_quat"])
    parts = []
    for r in refs:
        parts += [qrot(h, r["root_pos"] - sim["root_pos"]), qmul(h, r["root_quat"]),
                  qrot(h[None], r["body_pos"][sets.key] - sim["root_pos"]).ravel(), qrot(h, r["obj_pos"] - sim["root_pos"]),
                  qmul(h, r["obj_quat"])]
    return np.clip(np.concatenate(parts), -10, 10)


def proprio(sim) -> np.ndarray:
    """E.2 proprio, world frame: 3 + 4 + 2D + 13B + B values."""
    return np.concatenate([sim["root_pos"], sim["root_quat"], sim["joint_q"], sim["joint_qd"], sim["body_pos"].ravel(),
                           sim["body_quat"].ravel(), sim["body_lin_vel"].ravel(), sim["body_ang_vel"].ravel(), sim["contact"]])


def privileged(sim, ig_sim_w) -> np.ndarray:
    """G.2 head target: object state 13 (world), the B bodies' IG in the heading frame, object contact 1."""
    h = heading_inverse(sim["root_quat"])
    return np.concatenate([sim["obj_pos"], sim["obj_quat"], sim["obj_lin_vel"], sim["obj_ang_vel"],
                           qrot(h[None], ig_sim_w).ravel(), [sim["obj_contact"]]])
