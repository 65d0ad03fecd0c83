# SPDX-License-Identifier: MIT
"""Hand-made clips for the Rerun tests (no ../shared needed)."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from dreamwarp.assets.kinematics import forward_kinematics, local_quat_from_hinges, rotvec_from_local_quat
from dreamwarp.assets.smplx import body_index, generic_offsets
from dreamwarp.data.clip import HoiClip
from dreamwarp.rotations import quat_from_axis_angle

def make_clip(name: str = "sub1_box_000", t: int = 6, seed: int = 0) -> HoiClip:
    """A T-frame clip of the procedural box: turning pelvis, random joint angles, FK body poses.

    Contact labels: L_Wrist is -1, -1, 1, 1, 0, 0, ... ; the object flag is 0 then 1 from frame 2.
    """
    g = torch.Generator().manual_seed(seed)
    time = torch.arange(t, dtype=torch.float32) / 30.0
    root_pos = torch.stack([0.5 * time, 0.1 * torch.ones(t), 0.9 + 0.05 * torch.sin(time * 6)], -1)
    root_quat = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]).expand(t, 3), 0.3 + 1.2 * time)
    joints = 0.4 * (torch.rand(t, 153, generator=g) - 0.5)
    local = local_quat_from_hinges(joints)
    body_pos, body_quat = forward_kinematics(root_pos, root_quat, local, generic_offsets())
    contact = torch.zeros(t, 52)
    contact[:, 0] = -1.0
    wrist = torch.tensor([-1.0, -1.0, 1.0, 1.0] + [0.0] * max(t - 4, 0))[:t]
    contact[:, body_index("L_Wrist")] = wrist
    obj_contact = (torch.arange(t) >= 2).float()
    obj_pos = torch.stack([0.6 + 0.5 * time, 0.3 * torch.ones(t), 0.8 * torch.ones(t)], -1)
    obj_quat = quat_from_axis_angle(torch.tensor([1.0, 0.0, 0.0]).expand(t, 3), 0.5 * time)
    return HoiClip(name, name.split("_")[0], name.split("_")[1], root_pos, root_quat, rotvec_from_local_quat(local),
                   body_pos, body_quat, obj_pos, obj_quat, obj_contact, contact)


@pytest.fixture
def clip_factory() -> Callable[..., HoiClip]:
    return make_clip
