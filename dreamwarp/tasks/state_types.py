# SPDX-License-Identifier: MIT
"""The simulator-agnostic state contract that every task term reads.

:class:`BodyState` bundles one humanoid + object state per environment. The same type carries
the simulated state and reference (clip) frames; ``contact`` means different things for the two
(sim: 0/1 from a net contact force above 0.1 N against anything; reference: labels -1/0/1, see
docs/task.md#contacts).

Batch convention (chosen here, and matching ``dreamwarp.data.motion_library.Reference``): the
leading dims are the *batch shape*. A sim state has batch shape ``[N]``; a reference at K frame
offsets is ONE bundle with batch shape ``[N, K]`` (one gather from the motion library gives all
offsets); ``ref.at(k)`` returns the ``[N]`` bundle of offset k. Shapes below omit the batch dims.

Frames and conventions: world frame, z up, quaternions xyzw, the robot's B bodies in its
``RobotSpec.body_names`` order (body 0 is the root), its D = 3 (B - 1) DoF body-major (SMPL-X: 52, 153;
the shapes below are SMPL-X's).
``ig`` is the interaction-graph vector of each body to its nearest object surface point, in the
WORLD frame, with InterMimic's ``compute_sdf`` sign: ``body_pos - nearest_point`` (it points from
the point to the body). This is exactly ``kernels/interaction_graph.py``'s ``ig_world``; the
observation rotates it into the heading frame itself.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import torch

from dreamwarp.assets.robot import RobotSpec, default_robot


def field_shapes(robot: RobotSpec | None = None) -> dict[str, tuple[int, ...]]:
    """Trailing (per-element) shape of each field for a robot of B bodies and D hinges (default robot)."""
    robot = robot or default_robot()
    nb, nd = robot.num_bodies, robot.num_dofs
    return {
        "root_pos": (3,),
        "root_quat": (4,),
        "body_pos": (nb, 3),
        "body_quat": (nb, 4),
        "body_lin_vel": (nb, 3),
        "body_ang_vel": (nb, 3),
        "joint_q": (nd,),
        "joint_qd": (nd,),
        "obj_pos": (3,),
        "obj_quat": (4,),
        "obj_lin_vel": (3,),
        "obj_ang_vel": (3,),
        "contact": (nb,),
        "obj_contact": (),
        "ig": (nb, 3),
    }


FIELD_SHAPES: dict[str, tuple[int, ...]] = field_shapes()  # the default robot's (SMPL-X: B = 52, D = 153)


@dataclass
class BodyState:
    """Humanoid + object state; every tensor has the same batch shape ([N] or [N, K]).

    root_pos [3], root_quat [4] xyzw, body_pos [52, 3], body_quat [52, 4], body_lin_vel [52, 3],
    body_ang_vel [52, 3] (world frame), joint_q [153], joint_qd [153], obj_pos [3], obj_quat [4],
    obj_lin_vel [3], obj_ang_vel [3], contact [52], obj_contact [], ig [52, 3] (world frame,
    body - nearest object point).
    """

    root_pos: torch.Tensor
    root_quat: torch.Tensor
    body_pos: torch.Tensor
    body_quat: torch.Tensor
    body_lin_vel: torch.Tensor
    body_ang_vel: torch.Tensor
    joint_q: torch.Tensor
    joint_qd: torch.Tensor
    obj_pos: torch.Tensor
    obj_quat: torch.Tensor
    obj_lin_vel: torch.Tensor
    obj_ang_vel: torch.Tensor
    contact: torch.Tensor
    obj_contact: torch.Tensor
    ig: torch.Tensor

    # ------------------------------------------------------------------ construction
    @classmethod
    def zeros(
        cls,
        batch_shape: Sequence[int],
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        robot: RobotSpec | None = None,
    ) -> BodyState:
        """All-zero state with identity quaternions, shaped for ``robot`` (default robot)."""
        out = {}
        for name, tail in field_shapes(robot).items():
            t = torch.zeros(tuple(batch_shape) + tail, device=device, dtype=dtype)
            if name.endswith("quat"):
                t.select(-1, 3).fill_(1.0)  # fill_, not t[..., 3] = 1.0 (a host-to-device copy on a GPU)
            out[name] = t
        return cls(**out)

    @classmethod
    def from_object(cls, source: Any, **overrides: torch.Tensor) -> BodyState:
        """Take the same-named attributes of ``source`` (e.g. a motion-library ``Reference``).

        Fields missing on ``source`` must be given in ``overrides`` (for example ``ig``).
        """
        out = {}
        for f in fields(cls):
            if f.name in overrides:
                out[f.name] = overrides[f.name]
            elif hasattr(source, f.name):
                out[f.name] = getattr(source, f.name)
            else:
                raise ValueError(
                    f"BodyState.from_object: {type(source).__name__} has no field {f.name!r}; pass it as an override"
                )
        return cls(**out)

    @staticmethod
    def stack(states: Sequence[BodyState], dim: int = 1) -> BodyState:
        """Stack K bundles of batch shape [N] into one of batch shape [N, K] (``dim=1``)."""
        if not states:
            raise ValueError("BodyState.stack needs at least one state")
        return BodyState(**{f.name: torch.stack([getattr(s, f.name) for s in states], dim=dim) for f in fields(BodyState)})

    # ------------------------------------------------------------------ inspection
    @property
    def batch_shape(self) -> torch.Size:
        return self.root_pos.shape[:-1]

    @property
    def device(self) -> torch.device:
        return self.root_pos.device

    def validate(self, name: str = "state", robot: RobotSpec | None = None) -> BodyState:
        """Check every field's shape against the contract for ``robot`` (default robot); raise ValueError naming the field."""
        batch = self.batch_shape
        shapes = FIELD_SHAPES if robot is None else field_shapes(robot)
        for f in fields(self):
            t = getattr(self, f.name)
            if not isinstance(t, torch.Tensor):
                raise ValueError(f"{name}.{f.name} must be a torch.Tensor, got {type(t).__name__}")
            want = tuple(batch) + shapes[f.name]
            if tuple(t.shape) != want:
                raise ValueError(f"{name}.{f.name} has shape {tuple(t.shape)}, expected {want} (batch shape {tuple(batch)})")
            if t.device != self.device:
                raise ValueError(f"{name}.{f.name} is on {t.device}, the rest of {name} on {self.device}")
        return self

    # ------------------------------------------------------------------ transforms
    def map(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> BodyState:
        """Apply ``fn`` to every tensor."""
        return BodyState(**{f.name: fn(getattr(self, f.name)) for f in fields(self)})

    def at(self, k: int) -> BodyState:
        """Offset k of a [N, K] reference bundle -> batch shape [N]."""
        if len(self.batch_shape) < 2:
            raise ValueError(f"BodyState.at needs batch shape [N, K], this one is {tuple(self.batch_shape)}")
        return self.map(lambda t: t[:, k])

    def index(self, idx: torch.Tensor | slice) -> BodyState:
        """Select environments along the first batch dim."""
        return self.map(lambda t: t[idx])

    def clone(self) -> BodyState:
        return self.map(torch.clone)

    def to(self, device: str | torch.device) -> BodyState:
        return self.map(lambda t: t.to(device))
