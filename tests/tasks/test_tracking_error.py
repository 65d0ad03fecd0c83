# SPDX-License-Identifier: MIT
"""Key-body and object-point errors shared by terminations and metrics."""

import math

import pytest
import torch

from dreamwarp.rotations import quat_from_axis_angle
from dreamwarp.tasks.tracking_error import key_body_error, object_point_error, object_points_world


def test_key_body_error_ignores_pelvis_and_fingers():
    sim, ref = torch.zeros(1, 52, 3), torch.zeros(1, 52, 3)
    sim[0, 0] = 5.0  # pelvis: not a key body
    sim[0, 20] = 5.0  # a finger: not a key body
    sim[0, 1, 0] = 0.21  # L_Hip off by 21 cm
    assert key_body_error(sim, ref).item() == pytest.approx(0.01)


def test_object_points_pose_and_error():
    pts = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    q = quat_from_axis_angle(torch.tensor([[0.0, 0.0, 1.0]]), torch.tensor([math.pi / 2]))
    w = object_points_world(torch.tensor([[0.0, 0.0, 2.0]]), q, pts)
    assert torch.allclose(w, torch.tensor([[[0.0, 1.0, 2.0], [-1.0, 0.0, 2.0]]]), atol=1e-6)
    ident = torch.tensor([[0.0, 0.0, 0.0, 1.0]])
    ref = object_points_world(torch.tensor([[0.0, 0.0, 2.0]]), ident, pts)
    # rotating 90 deg about z moves both unit points by sqrt(2)
    assert object_point_error(w, ref).item() == pytest.approx(math.sqrt(2.0), rel=1e-6)
