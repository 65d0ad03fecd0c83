# SPDX-License-Identifier: MIT
"""An independent float64 numpy model of the InterMimic task on the G1 (docs/task.md: reward, terminations,
teacher and student observations; docs/task.md#the-g1-and-its-retargeting, docs/sources.md#g1).

The robot-independent arithmetic (quaternions, contacts, reward, terminations, observation layouts) is
reference_common.py's, shared with the SMPL-X model (hoi_reference.py); this module states what differs on a robot
whose body sets are looked up here by link name, not taken from ``dreamwarp``: the 20 tracked links (InterMimic's
G1 ``keyBodies`` in its order, following the SMPL-X bodies ``keyIndex``), which are also its contact bodies; the hands (links named ``left_/right_`` + ``wrist``/``hand``);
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
from reference_common import ang_vel, clip_arrays, lin_vel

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

    clamp = True  # the G1 clamps every reward factor to [0, 1]
    fall_height = FALL_HEIGHT

    @property
    def num_bodies(self) -> int:
        return len(self.names)

    @property
    def contact(self) -> np.ndarray:
        """The contact bodies are the tracked ones."""
        return self.key

    @property
    def rotation(self) -> np.ndarray:
        """The rotation reward averages over the tracked bodies."""
        return self.key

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
    g = clip_arrays(clip)
    root = g["root_pos"] * SCALE
    root[:, 2] = root_height
    body_pos, body_quat = g["body_pos"][:, sets.follow] * SCALE, g["body_quat"][:, sets.follow]
    obj_pos = g["obj_pos"] * SCALE
    contact = np.zeros((L, sets.num_bodies))
    contact[:, sets.key] = g["contact"][:, sets.follow[sets.key]]
    return {"root_pos": root[f], "root_quat": g["root_quat"][f], "body_pos": body_pos[f], "body_quat": body_quat[f],
            "obj_pos": obj_pos[f], "obj_quat": g["obj_quat"][f], "contact": contact[f], "obj_contact": g["obj_contact"][f],
            "body_lin_vel": lin_vel(body_pos, f), "body_ang_vel": ang_vel(body_quat, f),
            "obj_lin_vel": lin_vel(obj_pos, f), "obj_ang_vel": ang_vel(g["obj_quat"], f)}

