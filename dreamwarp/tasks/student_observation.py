# SPDX-License-Identifier: MIT
"""Non-privileged observation groups and the privileged targets (docs/task.md#student-observation).

* ``proprio`` [N, 1041]: what DreamMimic's student keeps of the raw sim state once the privileged
  parts are removed (``removePrivilegedObs``): root pos 3 and quat 4 (world), DoF pos 153 and vel
  153, body pos 156, quat 208, lin vel 156, ang vel 156 (world), sim contact flags 52.
* ``goal`` [N, 77 * K]: per reference horizon (``studentRefGoal``, horizons 1 and 16): reference
  root displacement in the current heading frame 3, reference root rotation in that frame 4, the 21
  reference key-body positions relative to the current root in that frame 63, the reference object
  position relative to the root in that frame 3, the reference object rotation in that frame 4;
  each clamped to +-10 (E.2). The reference truncation of 1195 -> 1189 values is a quirk we do not
  reproduce: all 154 goal values are kept.
* ``privileged`` [N, 170]: the world-model head target: object state 13 (world position, quat,
  linear and angular velocity), the 52 IG vectors in the heading frame 156, the object contact flag
  1 (G.2; the reference truncates to 164 values, a quirk not reproduced).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dreamwarp.assets.robot import RobotSpec, default_robot, for_robot
from dreamwarp.body_index import index_tensor
from dreamwarp.rotations import heading_quat_inverse, quat_apply, quat_mul
from dreamwarp.tasks.state_types import BodyState

def proprio_dim(robot: RobotSpec | None = None) -> int:
    """Width of the proprio group: root 3 + 4, joints 2 D, bodies B x (3 + 4 + 3 + 3), contacts B (1041 for SMPL-X)."""
    r = robot or default_robot()
    return 3 + 4 + 2 * r.num_dofs + 13 * r.num_bodies + r.num_bodies


def goal_dim_per_horizon(robot: RobotSpec | None = None) -> int:
    """Goal width per horizon: root 3 + 4, key bodies 3 K, object 3 + 4 (77 for SMPL-X)."""
    return 3 + 4 + 3 * len((robot or default_robot()).key_body_ids) + 3 + 4


def privileged_dim(robot: RobotSpec | None = None) -> int:
    """Privileged width: object state 13, IG 3 B, object contact 1 (170 for SMPL-X)."""
    return 13 + 3 * (robot or default_robot()).num_bodies + 1


PROPRIO_DIM = proprio_dim()  # 1041, docs/task.md#student-observation (default robot)
GOAL_DIM_PER_HORIZON = goal_dim_per_horizon()  # 77, docs/task.md#student-observation
PRIVILEGED_DIM = privileged_dim()  # 170, docs/task.md#student-observation (DreamMimic truncates to 164)


@dataclass(frozen=True)
class StudentObsConfig:
    """Student observation settings (docs/task.md#student-observation)."""

    goal_offsets: tuple[int, ...] = (1, 16)  # studentRefGoal horizons
    goal_clamp: float = 10.0  # all goal values clamped to +-10
    key_body_ids: tuple[int, ...] = default_robot().key_body_ids  # the robot's (for_robot; default SMPL-X's)

    def for_robot(self, robot: RobotSpec) -> StudentObsConfig:
        """This config with ``robot``'s key bodies (see :func:`dreamwarp.assets.robot.for_robot`)."""
        return for_robot(self, robot, {"key_body_ids": "key_body_ids"})


def proprio_observation(sim: BodyState) -> torch.Tensor:
    """sim [N] -> [N, 1041] (world frame, no object or interaction information)."""
    n = sim.batch_shape[0]
    return torch.cat(
        [
            sim.root_pos, sim.root_quat, sim.joint_q, sim.joint_qd,
            sim.body_pos.reshape(n, -1), sim.body_quat.reshape(n, -1),
            sim.body_lin_vel.reshape(n, -1), sim.body_ang_vel.reshape(n, -1), sim.contact,
        ],
        dim=-1,
    )


def goal_observation(sim: BodyState, ref: BodyState, cfg: StudentObsConfig = StudentObsConfig()) -> torch.Tensor:
    """sim [N], ref [N, K] at ``cfg.goal_offsets`` -> [N, 77 K]."""
    n = sim.batch_shape[0]
    h = heading_quat_inverse(sim.root_quat)  # [N, 4]
    keys = index_tensor(cfg.key_body_ids, sim.device)
    parts = []
    for k in range(ref.batch_shape[1]):
        r = ref.at(k)
        d_root = quat_apply(h, r.root_pos - sim.root_pos)
        q_root = quat_mul(h, r.root_quat)
        rel_keys = r.body_pos[:, keys] - sim.root_pos[:, None]
        keys_h = quat_apply(h[:, None].expand(n, len(cfg.key_body_ids), 4), rel_keys).reshape(n, -1)
        obj = quat_apply(h, r.obj_pos - sim.root_pos)
        q_obj = quat_mul(h, r.obj_quat)
        parts += [d_root, q_root, keys_h, obj, q_obj]
    return torch.cat(parts, dim=-1).clamp(-cfg.goal_clamp, cfg.goal_clamp)


def privileged_observation(sim: BodyState) -> torch.Tensor:
    """sim [N] -> [N, 170]: object state 13 (world), IG 156 (heading frame), object contact 1."""
    n = sim.batch_shape[0]
    h = heading_quat_inverse(sim.root_quat)
    ig_h = quat_apply(h[:, None].expand(n, sim.ig.shape[1], 4), sim.ig).reshape(n, -1)
    return torch.cat(
        [sim.obj_pos, sim.obj_quat, sim.obj_lin_vel, sim.obj_ang_vel, ig_h, sim.obj_contact[:, None]], dim=-1
    )
