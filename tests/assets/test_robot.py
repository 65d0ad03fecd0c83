# SPDX-License-Identifier: MIT
"""RobotSpec: the SMPL-X spec is the table's, configs take a robot's body sets, and no module outside the
asset layer (and the clip format) imports the SMPL-X constants."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
import torch

from dreamwarp.assets import smplx
from dreamwarp.assets.robot import default_robot, for_robot
from dreamwarp.tasks.rewards import RewardConfig
from dreamwarp.tasks.teacher_observation import TeacherObsConfig

ROOT = Path(__file__).resolve().parents[2]


def test_smplx_spec_is_the_table():
    r = smplx.SMPLX
    assert default_robot() is r
    assert (r.num_bodies, r.num_joints, r.num_dofs) == (52, 51, 153)
    assert r.body_names == smplx.BODY_NAMES and r.parents == smplx.PARENTS and r.dof_names == smplx.DOF_NAMES
    assert r.key_body_ids == smplx.KEY_BODY_IDS and len(r.contact_body_ids) == 31 and r.no_hand_body_ids == smplx.NO_HAND_BODY_IDS
    assert [r.body_names[i] for i in r.foot_body_ids] == ["L_Ankle", "L_Toe", "R_Ankle", "R_Toe"]
    assert [r.dof_names[d] for d in r.knee_quirk_dofs] == ["L_Knee_z", "R_Knee_z"]
    assert r.body_names[r.camera_mount_body] == "Pelvis" and r.armature == 0.02
    kp, _ = r.pd_gains()
    assert kp[r.dof_names.index("L_Hip_x")] == 800 and kp[r.dof_names.index("L_Index1_x")] == 100
    assert r.total_mass() == pytest.approx(74.07, abs=0.01)
    with pytest.raises(KeyError, match="unknown SMPL-X body 'Tail'"):
        r.body_index("Tail")


def test_b5_mapping_comes_from_the_ranges():
    r = smplx.SMPLX
    lo, hi = r.dof_limits(torch.float64)
    offset, scale = r.action_offset_scale(offset_quirk=False, knee_quirk=False, dtype=torch.float64)
    assert torch.allclose(offset, (hi + lo) / 2) and torch.allclose(scale, (hi - lo) / 2)
    _, scale = r.action_offset_scale(dtype=torch.float64)
    assert scale[5] == 5.0 and scale[17] == 5.0
    with pytest.raises(ValueError, match="knee DoF index 153"):
        r.action_offset_scale(knee_dofs=(153,))


def test_configs_take_the_robots_body_sets():
    small = dataclasses.replace(smplx.SMPLX, name="small", bodies=smplx.SMPLX.bodies, key_body_ids=(1, 2),
                                left_hand_ids=(17,), right_hand_ids=(36,))
    cfg = RewardConfig().for_robot(small)
    assert cfg.key_body_ids == (1, 2) and cfg.left_hand_ids == (17,) and cfg.contact_body_ids == smplx.CONTACT_BODY_IDS
    chosen = RewardConfig(key_body_ids=(3, 4))  # set on purpose: kept
    assert chosen.for_robot(small).key_body_ids == (3, 4)
    assert TeacherObsConfig().for_robot(small).key_body_ids == (1, 2)
    tiny = dataclasses.replace(small, bodies=smplx.SMPLX.bodies[:3], key_body_ids=(1, 2), contact_body_ids=(1,),
                               left_hand_ids=(1,), right_hand_ids=(2,), no_hand_body_ids=(0,), foot_body_ids=(2,), knee_quirk_dofs=())
    with pytest.raises(ValueError, match="key_body_ids = \\(40, 41\\) names bodies outside robot 'small'"):
        for_robot(RewardConfig(key_body_ids=(40, 41)), tiny, {"key_body_ids": "key_body_ids"})


def test_only_the_asset_layer_and_the_clip_format_import_smplx():
    allowed = {"dreamwarp/assets/smplx.py", "dreamwarp/assets/robot.py", "dreamwarp/data/clip.py"}
    pattern = re.compile(r"^\s*from dreamwarp\.assets(\.smplx| import smplx)\b", re.M)
    offenders = sorted(str(p.relative_to(ROOT)) for d in ("dreamwarp", "kernels") for p in (ROOT / d).rglob("*.py")
                       if pattern.search(p.read_text()) and str(p.relative_to(ROOT)) not in allowed)
    assert offenders == [], f"modules that import the SMPL-X constants instead of taking a RobotSpec: {offenders}"
