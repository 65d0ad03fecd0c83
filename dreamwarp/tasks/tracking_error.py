# SPDX-License-Identifier: MIT
"""Tracking errors shared by terminations (docs/task.md#terminations) and evaluation metrics (docs/task.md#evaluation).

All distances are in meters. Key-body error is the mean Euclidean distance over the 21 key bodies
(Pelvis excluded); object error is the mean distance over the object's surface points placed at
the simulated and the reference pose (so it couples position and rotation).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from dreamwarp.assets.robot import default_robot
from dreamwarp.body_index import index_tensor
from dreamwarp.rotations import quat_apply


def object_points_world(obj_pos: torch.Tensor, obj_quat: torch.Tensor, local_points: torch.Tensor) -> torch.Tensor:
    """Object-frame points placed at a pose: [N, 3], [N, 4], [N, P, 3] or [P, 3] -> [N, P, 3]."""
    if local_points.dim() == 2:
        local_points = local_points.expand(obj_pos.shape[0], -1, -1)
    q = obj_quat[:, None, :].expand(local_points.shape[:-1] + (4,))
    return obj_pos[:, None, :] + quat_apply(q, local_points)


def key_body_error(
    sim_body_pos: torch.Tensor, ref_body_pos: torch.Tensor, key_body_ids: Sequence[int] | None = None
) -> torch.Tensor:
    """Mean key-body position error: [N, B, 3], [N, B, 3] -> [N] (m); key bodies default to the default robot's."""
    ids = index_tensor(default_robot().key_body_ids if key_body_ids is None else key_body_ids, sim_body_pos.device)
    return (sim_body_pos[:, ids] - ref_body_pos[:, ids]).norm(dim=-1).mean(dim=-1)


def object_point_error(sim_points: torch.Tensor, ref_points: torch.Tensor) -> torch.Tensor:
    """Mean object surface-point error: [N, P, 3], [N, P, 3] -> [N] (m)."""
    return (sim_points - ref_points).norm(dim=-1).mean(dim=-1)


def tracking_errors(
    sim_body_pos: torch.Tensor, ref_body_pos: torch.Tensor, sim_obj_pos: torch.Tensor, sim_obj_quat: torch.Tensor,
    ref_obj_pos: torch.Tensor, ref_obj_quat: torch.Tensor, local_points: torch.Tensor,
    key_body_ids: Sequence[int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Key-body error [N] (over ``key_body_ids``, default the default robot's) and object surface-point error [N]
    (m) of a sim state against a reference frame."""
    kb = key_body_error(sim_body_pos, ref_body_pos, key_body_ids)
    obj = object_point_error(object_points_world(sim_obj_pos, sim_obj_quat, local_points),
                             object_points_world(ref_obj_pos, ref_obj_quat, local_points))
    return kb, obj
