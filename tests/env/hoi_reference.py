# SPDX-License-Identifier: MIT
"""The SMPL-X part of the independent float64 numpy model of the InterMimic task (docs/task.md#humanoid,
docs/task.md#reward): the body sets, looked up by name, and the reference frame of a clip. The robot-independent
arithmetic (quaternions, contacts, reward, terminations, observation layouts) is reference_common.py's.

The SMPL-X sets: the 21 key bodies, the 31 contact bodies (key + finger tips), the hands, the no-hand bodies and the
two D.3 quirks (key-list positions used as 52-body indices); every rotation reward body; no factor clamp; the fall
height the termination config's. The reference frame is the clip's own, velocities its backward differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from reference_common import ang_vel, clip_arrays, lin_vel

# ------------------------------------------------------------------ body sets (docs/task.md#humanoid)
BODY_NAMES_KEY = ("L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe", "Torso", "Spine",
                  "Chest", "Neck", "Head", "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist", "R_Thorax", "R_Shoulder",
                  "R_Elbow", "R_Wrist")
FINGERTIPS = tuple(f"{s}_{f}3" for s in ("L", "R") for f in ("Index", "Middle", "Pinky", "Ring", "Thumb"))
LEFT_HAND = np.arange(17, 33)
RIGHT_HAND = np.arange(36, 52)
NO_HAND = np.r_[0:18, 33:37]
OTHER_CONTACT = np.arange(0, 17)  # D.3 quirk: range(31) minus the hand ids
ANKLE_QUIRK = np.array([2, 3, 6, 7])  # D.3 quirk: key-list positions used as 52-body indices
NUM_BODIES = 52


@dataclass(frozen=True)
class SmplxSets:
    """SMPL-X's body index sets (reference_common.BodySets): key and contact bodies by name, the rest fixed."""

    key: np.ndarray  # [21]
    contact: np.ndarray  # [31]
    left = LEFT_HAND
    right = RIGHT_HAND
    no_hand = NO_HAND
    rotation = np.arange(NUM_BODIES)  # the rotation reward averages over every body
    ankle_quirk = ANKLE_QUIRK
    other_contact = OTHER_CONTACT
    clamp = False
    fall_height = None  # the termination config's


def body_sets(body_names) -> SmplxSets:
    """The sets with the key bodies [21] and contact bodies [31] looked up by name."""
    names = list(body_names)
    key = np.array([names.index(n) for n in BODY_NAMES_KEY])
    return SmplxSets(key, np.array([names.index(n) for n in BODY_NAMES_KEY + FINGERTIPS]))


# ------------------------------------------------------------------ reference frames from the clips
def clip_frame(clip, f: int) -> dict[str, np.ndarray]:
    """Reference quantities of one clip frame (f clamped to the clip), float64."""
    f = min(max(f, 0), clip.num_frames - 1)
    g = clip_arrays(clip)
    out = {k: v[f] for k, v in g.items()}
    out.update(body_lin_vel=lin_vel(g["body_pos"], f), body_ang_vel=ang_vel(g["body_quat"], f),
               obj_lin_vel=lin_vel(g["obj_pos"], f), obj_ang_vel=ang_vel(g["obj_quat"], f))
    return out
