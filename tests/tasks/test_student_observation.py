# SPDX-License-Identifier: MIT
"""Student observation groups against hand computations."""

import math

import torch

from dreamwarp.rotations import quat_from_axis_angle
from dreamwarp.tasks.state_types import BodyState
from dreamwarp.tasks.student_observation import (
    GOAL_DIM_PER_HORIZON, PRIVILEGED_DIM, PROPRIO_DIM, goal_observation, privileged_observation, proprio_observation,
)


def _turned_state(yaw: float) -> BodyState:
    s = BodyState.zeros([1])
    s.root_pos[:] = torch.tensor([1.0, 2.0, 0.9])
    s.root_quat[:] = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]), torch.tensor(yaw))
    return s


def test_dimensions_match_reference():
    s = BodyState.zeros([3])
    assert proprio_observation(s).shape == (3, PROPRIO_DIM) == (3, 1041)
    ref = BodyState.stack([BodyState.zeros([3]), BodyState.zeros([3])])
    assert goal_observation(s, ref).shape == (3, 2 * GOAL_DIM_PER_HORIZON) == (3, 154)
    assert privileged_observation(s).shape == (3, PRIVILEGED_DIM) == (3, 170)


def test_goal_is_in_heading_frame_and_clamped():
    sim = _turned_state(math.pi / 2)  # facing +y
    r = _turned_state(math.pi / 2)
    r.root_pos[:] = torch.tensor([1.0, 3.0, 0.9])  # 1 m ahead of the sim root
    r.obj_pos[:] = torch.tensor([1.0, 40.0, 0.5])  # far away: clamped
    g = goal_observation(sim, BodyState.stack([r]))
    assert torch.allclose(g[0, :3], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)  # ahead = +x of the heading frame
    assert torch.allclose(g[0, 3:7].abs(), torch.tensor([0.0, 0.0, 0.0, 1.0]), atol=1e-6)  # same heading
    obj = g[0, 70:73]
    assert obj[0] == 10.0 and abs(float(obj[1])) < 1e-5  # 38 m ahead clamped to 10


def test_privileged_object_state_and_ig_rotation():
    s = _turned_state(math.pi / 2)
    s.obj_pos[:] = torch.tensor([0.5, 0.5, 0.2])
    s.ig[0, 3] = torch.tensor([0.0, 1.0, 0.0])  # world +y = heading +x when facing +y
    s.obj_contact[:] = 1.0
    p = privileged_observation(s)
    assert torch.allclose(p[0, :3], torch.tensor([0.5, 0.5, 0.2]))
    assert torch.allclose(p[0, 13 + 9 : 13 + 12], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)
    assert p[0, -1] == 1.0
