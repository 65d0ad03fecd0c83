# SPDX-License-Identifier: MIT
"""The sizes a student env of a robot gives its policy and world model (docs/task.md#student-observation), and the
world-model configs that fit them (a new one of a preset, or a check of a warm-started one)."""

from __future__ import annotations

import dataclasses
from typing import Any

from dreamwarp.assets.robot import RobotSpec, for_robot
from dreamwarp.assets.robots import DEFAULT_ROBOT
from dreamwarp.errors import UserError
from dreamwarp.kernels.depth_camera import DepthCameraConfig
from dreamwarp.models.wm_config import WorldModelConfig, preset
from dreamwarp.tasks.student_observation import (
    StudentObsConfig,
    goal_dim_per_horizon,
    privileged_dim,
    proprio_dim,
)

OBJ_STATE_DIM = 13  # G.2: the privileged group's object state (position 3, quaternion 4, velocities 3 + 3)
GOAL_OBJECT_DIM = 7  # E.2: each goal horizon ends with the reference object's position 3 and quaternion 4
GOAL_MODES = ("full", "object_pose")  # StudentPolicyConfig.goal_mode: the goal the policy and world model read


def observation_dims(robot: RobotSpec | None = None) -> dict[str, int]:
    """The student env's group widths for ``robot`` (default SMPL-X; docs/task.md#student-observation): proprio
    (1041), goal (2 x 77 = 154), privileged (170 = obj_state 13 | IG 3 B | contact 1), IG (156), actions (153)."""
    from dreamwarp.assets.robot import default_robot

    r = robot or default_robot()
    horizons = len(StudentObsConfig().goal_offsets)
    priv = privileged_dim(r)
    return {"proprio": proprio_dim(r), "goal_horizons": horizons, "goal_per_horizon": goal_dim_per_horizon(r),
            "goal": horizons * goal_dim_per_horizon(r), "privileged": priv, "ig": priv - OBJ_STATE_DIM - 1,
            "action": r.num_dofs}


def policy_sizes(robot: RobotSpec | None = None) -> dict[str, int]:
    """The StudentPolicyConfig fields that follow the env (robot) rather than the recipe."""
    d = observation_dims(robot)
    return {"action_dim": d["action"], "proprio_dim": d["proprio"], "goal_horizons": d["goal_horizons"],
            "goal_per_horizon": d["goal_per_horizon"], "goal_object_start": d["goal_per_horizon"] - GOAL_OBJECT_DIM}


def world_model_dims(robot: RobotSpec | None = None, goal_mode: str = "full") -> dict[str, Any]:
    """The sizes the student env of ``robot`` (default SMPL-X) gives the world model: prop = proprio + goal (the
    goal the student reads: ``goal_mode`` "object_pose" keeps the object pose of each horizon only), actions, image
    [C, H, W] (the robot's camera config), IG, object state."""
    from dreamwarp.assets.robot import default_robot

    r = robot or default_robot()
    cam = for_robot(DepthCameraConfig(), r, {"mount_body": "camera_mount_body"})
    d = observation_dims(r)
    goal = d["goal"] if goal_mode == "full" else d["goal_horizons"] * GOAL_OBJECT_DIM
    return {"prop_dim": d["proprio"] + goal, "action_dim": d["action"],
            "image_shape": (2, cam.out_height, cam.out_width), "ig_dim": d["ig"], "obj_state_dim": OBJ_STATE_DIM}


def new_world_model_config(name: str, robot: RobotSpec | None = None, goal_mode: str = "full") -> WorldModelConfig:
    """World-model preset ``name`` with the student env's sizes (as train-wm fits a preset to its rollouts)."""
    cfg, d = preset(name), world_model_dims(robot, goal_mode)
    c, h, w = d["image_shape"]
    if h != w:
        raise UserError(f"the student camera's images are {h} x {w}; the world model's encoder needs square ones")
    enc = dataclasses.replace(cfg.encoder, use_image=True, image_channels=c, image_size=h)
    heads = dataclasses.replace(cfg.heads, ig_dim=d["ig_dim"], obj_state_dim=d["obj_state_dim"])
    return dataclasses.replace(cfg, prop_dim=d["prop_dim"], action_dim=d["action_dim"], encoder=enc, heads=heads)


def check_world_model(cfg: WorldModelConfig, where: str, robot: RobotSpec | None = None,
                      goal_mode: str = "full") -> None:
    """UserError naming ``where`` when a world model cannot filter the student env's observations (of ``robot``,
    with the goal of ``goal_mode``)."""
    d = world_model_dims(robot, goal_mode)
    have = {"prop_dim": cfg.prop_dim, "action_dim": cfg.action_dim, "image_shape": cfg.image_shape,
            "ig_dim": cfg.heads.ig_dim, "obj_state_dim": cfg.heads.obj_state_dim}
    bad = {k: (have[k], v) for k, v in d.items() if have[k] != v}
    if bad:
        shown = ", ".join(f"{k} {a} (the env gives {b})" for k, (a, b) in bad.items())
        name = (robot.name if robot is not None else DEFAULT_ROBOT)
        raise UserError(f"{where}: the world model does not fit the student env of robot {name}: {shown}")
