# SPDX-License-Identifier: MIT
"""The robot registry (docs/training.md#the-students-robot): names -> RobotSpecs, clear errors for unknown names and missing assets."""

from __future__ import annotations

import pytest

from dreamwarp.assets.robots import ROBOT_NAMES, get_robot
from dreamwarp.assets.smplx import SMPLX


def test_names_and_default():
    assert ROBOT_NAMES[0] == "smplx" and get_robot("smplx") is SMPLX
    with pytest.raises(ValueError, match="unknown robot .h1.; robots are smplx, g1, g1-nohands"):
        get_robot("h1")


def test_missing_g1_asset_names_where_it_looked(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"g1_29dof_with_hand.urdf was not found .*--assets"):
        get_robot("g1", tmp_path)


def test_g1_overrides_reach_the_term_configs(g1_assets):
    from dreamwarp.kernels.depth_camera import DepthCameraConfig

    from dreamwarp.assets.robot import for_robot
    from dreamwarp.tasks.rewards import RewardConfig
    from dreamwarp.tasks.terminations import TerminationConfig

    g1 = get_robot("g1", g1_assets)  # the mini G1 everywhere, the real one where ../shared is
    assert TerminationConfig().for_robot(g1).termination_height == 0.15
    assert TerminationConfig(termination_height=0.4).for_robot(g1).termination_height == 0.4  # chosen on purpose: kept
    assert TerminationConfig().for_robot(SMPLX).termination_height == TerminationConfig().termination_height
    r = RewardConfig().for_robot(g1)
    assert r.rotation_body_ids == g1.key_body_ids and r.key_body_ids == g1.key_body_ids and r.factor_clamp == (0.0, 1.0)
    cam = for_robot(DepthCameraConfig(), g1, {"mount_body": "camera_mount_body"})
    assert cam.mount_body == g1.body_index("d435_link") and cam.offset == (0.0, 0.0, 0.0)


def test_rotation_reward_over_the_tracked_bodies_only():
    import dataclasses
    import math

    import torch

    from dreamwarp.tasks.rewards import RewardConfig, rotation_reward
    from dreamwarp.tasks.state_types import BodyState, field_shapes

    shapes = field_shapes()
    zeros = {k: torch.zeros((1,) + s) for k, s in shapes.items()}
    for k in ("root_quat", "obj_quat"):
        zeros[k][..., 3] = 1.0
    zeros["body_quat"][..., 3] = 1.0
    zeros["ig"] += 10.0  # far from the object: weights 1 - exp(-50) ~ 1
    ref = BodyState(**zeros)
    sim_q = zeros["body_quat"].clone()
    sim_q[0, 5] = torch.tensor([math.sin(0.3), 0.0, 0.0, math.cos(0.3)])  # body 5 turned 0.6 rad about x
    sim = dataclasses.replace(ref, body_quat=sim_q)
    cfg = RewardConfig()
    assert torch.allclose(rotation_reward(sim, ref, cfg), torch.tensor([math.exp(-cfg.r * 0.6 / 52)]), atol=1e-6)
    sub = dataclasses.replace(cfg, rotation_body_ids=(5, 6))
    assert torch.allclose(rotation_reward(sim, ref, sub), torch.tensor([math.exp(-cfg.r * 0.6 / 2)]), atol=1e-6)
    assert torch.allclose(rotation_reward(sim, ref, dataclasses.replace(cfg, rotation_body_ids=(1, 2))), torch.ones(1))
