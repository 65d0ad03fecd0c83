# SPDX-License-Identifier: MIT
"""InterMimic's two index quirks of the reward (docs/task.md#reward) touch the same bodies on the G1 as on SMPL-X
(docs/task.md#the-g1-and-its-retargeting): the r_p weight 1 on the links standing for L_Knee, L_Ankle, R_Knee,
R_Ankle, and the "other" contact average over those standing for SMPL-X bodies 0-16 (Pelvis to L_Elbow).

Each set is named link by link here, checked against the independent model's (g1_reference.py, by keyIndex) and
against the SMPL-X bodies the links follow, then the reward is shown to weigh exactly those links: a displaced
ankle roll link lowers r_p as a weight-1 body does, an untracked hip pitch link (where the weight landed while
the quirk used list positions as body indices) not at all. The mini G1 (tests/assets/fixtures/mini_g1.urdf)
everywhere, the real G1 (and the hand-less G1) where ../shared/assets/g1 exists.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from dreamwarp.assets.robots import get_robot
from dreamwarp.assets.smplx import SMPLX
from dreamwarp.tasks.rewards import RewardConfig, other_contact_reward, position_reward
from dreamwarp.tasks.state_types import BodyState

sys.path.insert(0, str(Path(__file__).parent))
import g1_reference as G

ANKLE_LINKS = ["left_knee_link", "left_ankle_roll_link", "right_knee_link", "right_ankle_roll_link"]
OTHER_LINKS = ["pelvis", "left_hip_yaw_link", "left_knee_link", "left_ankle_roll_link", "right_hip_yaw_link",
               "right_knee_link", "right_ankle_roll_link", "torso_link", "mid360_link", "left_shoulder_yaw_link",
               "left_elbow_link"]


def _names(robot, ids) -> list[str]:
    return [robot.body_names[i] for i in ids]


def test_smplx_quirks_stay_the_index_rule():
    """SMPL-X: the key-list positions 2, 3, 6, 7 of the feet and range(31) minus the hands, as body indices."""
    cfg = RewardConfig().for_robot(SMPLX)
    assert _names(SMPLX, cfg.ankle_weight_ids()) == ["L_Knee", "L_Ankle", "R_Knee", "R_Ankle"]
    assert cfg.other_contact_ids() == list(range(17)) and SMPLX.body_names[16] == "L_Elbow"


def test_the_g1_quirks_touch_the_bodies_they_name(g1_assets):
    robot = get_robot("g1", g1_assets)
    cfg = RewardConfig().for_robot(robot)
    assert _names(robot, cfg.ankle_weight_ids()) == ANKLE_LINKS
    assert _names(robot, cfg.other_contact_ids()) == OTHER_LINKS
    # the SMPL-X bodies they stand for (keyIndex; the pelvis for the Pelvis)
    follows = lambda ids: [SMPLX.body_names[robot.clip_body_ids[i]] for i in ids]
    assert follows(cfg.ankle_weight_ids()) == ["L_Knee", "L_Ankle", "R_Knee", "R_Ankle"]
    assert follows(cfg.other_contact_ids()) == ["Pelvis", "L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle",
                                                "Torso", "Head", "L_Shoulder", "L_Elbow"]
    sets = G.g1_sets(robot.body_names, robot.urdf)  # the independent model's, by keyIndex
    assert cfg.ankle_weight_ids() == sets.ankle_quirk.tolist() and cfg.other_contact_ids() == sets.other_contact.tolist()
    # quirks off: the feet (the G1 has no toes) and every non-hand contact body (the right arm comes in)
    assert _names(robot, RewardConfig(ankle_weight_quirk=False).for_robot(robot).ankle_weight_ids()) == [
        "left_ankle_roll_link", "right_ankle_roll_link"]
    off = _names(robot, RewardConfig(other_contact_quirk=False).for_robot(robot).other_contact_ids())
    assert off == OTHER_LINKS[1:] + ["right_shoulder_yaw_link", "right_elbow_link"]
    assert cfg.for_robot(robot) == cfg  # resolving twice changes nothing


def test_the_handless_g1_quirks(assets_dir):
    from dreamwarp.assets.g1 import G1_NOHANDS_MJCF

    if not (assets_dir / G1_NOHANDS_MJCF).is_file():
        pytest.skip(f"needs {assets_dir / G1_NOHANDS_MJCF} (the hand-less G1 of ../shared/assets); not present here")
    robot = get_robot("g1-nohands", assets_dir)
    cfg = RewardConfig().for_robot(robot)
    assert _names(robot, cfg.ankle_weight_ids()) == ANKLE_LINKS
    assert _names(robot, cfg.other_contact_ids()) == [n for n in OTHER_LINKS if n != "mid360_link"]


def test_the_g1_reward_weighs_the_named_bodies(mini_g1_assets):
    """r_p and r_cg_other on one mini-G1 state against hand-computed values: far from the object (w_b = e^-5) a
    0.1 m error costs exp(-30 0.01 w / 20), w = 1 on the quirk's links; a missed reference contact costs
    exp(-5 / 11) on the 11 "other" links and nothing elsewhere."""
    robot = get_robot("g1", mini_g1_assets)
    cfg = RewardConfig().for_robot(robot)
    w_far = math.exp(-5.0)

    def pair():
        sim, ref = BodyState.zeros((1,), robot=robot), BodyState.zeros((1,), robot=robot)
        ref.ig[..., 0] = 1.0  # |ig| = 1 m from the object: w_b = e^-5
        return sim, ref

    for link, w in (("left_ankle_roll_link", 1.0), ("right_knee_link", 1.0), ("left_hip_yaw_link", w_far),
                    ("left_hip_pitch_link", 0.0)):  # untracked: not in r_p at all
        sim, ref = pair()
        sim.body_pos[0, robot.body_index(link), 0] = 0.1
        got = position_reward(sim, ref, cfg).item()
        assert got == pytest.approx(math.exp(-30 * 0.01 * w / 20), rel=1e-6, abs=1e-7), link
    for link, touched in (("pelvis", True), ("left_elbow_link", True), ("mid360_link", True),
                          ("right_elbow_link", False), ("d435_link", False), ("left_shoulder_pitch_link", False)):
        sim, ref = pair()
        ref.contact[0, robot.body_index(link)] = 1.0  # the reference touches, the robot does not
        got = other_contact_reward(sim, ref, cfg).item()
        assert got == pytest.approx(math.exp(-5 / 11) if touched else 1.0, rel=1e-6), link
