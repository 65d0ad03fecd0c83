# SPDX-License-Identifier: MIT
"""Body-object distances and contact labels of the synthetic clips, computed from the geometry.

Each humanoid geom (docs/task.md#humanoid, :data:`dreamwarp.data.clip.CLIP_ROBOT` bodies) is represented
by sample points with a radius (capsule: points on its segment; sphere: its centre; box: a grid on
its faces, radius 0); the distance of a body to a procedural object (a union of boxes) is the
smallest signed box distance of its samples minus their radius (negative = penetration).

Labels follow the semantics measured on OMOMO (docs/task.md#clip-format): 1 = touching the object, -1 =
must not touch, 0 = unconstrained. Arm bodies (forearm, wrist, fingers) are 1 within
:data:`CONTACT_DISTANCE` of the object, 0 while another body of the same arm touches it, and -1
otherwise (OMOMO hands are -1 in 95% of the frames without object contact); feet are always 0
(they touch the ground); every other body is -1. The object flag is 1 when any body touches.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch

from dreamwarp.assets.objects import BoxPrimitive
from dreamwarp.data.clip import CLIP_ROBOT
from dreamwarp.rotations import quat_to_matrix

CONTACT_DISTANCE = 0.025  # m; a body within this distance of the object surface is "touching"
CAPSULE_SAMPLES = 7  # points along each capsule segment
BOX_GRID = (4, 4, 2)  # samples per axis of a geom box: a 4 x 4 grid on each z face (the largest faces of every humanoid box)

LEFT_ARM_IDS: tuple[int, ...] = (CLIP_ROBOT.body_index("L_Elbow"),) + CLIP_ROBOT.left_hand_ids  # forearm, wrist, fingers
RIGHT_ARM_IDS: tuple[int, ...] = (CLIP_ROBOT.body_index("R_Elbow"),) + CLIP_ROBOT.right_hand_ids
FOOT_IDS: tuple[int, ...] = tuple(CLIP_ROBOT.body_index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe"))


@functools.lru_cache(maxsize=None)
def _samples() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    bodies, points, radii = [], [], []
    for b, spec in enumerate(CLIP_ROBOT.bodies):
        g = spec.geom
        if g.kind == "capsule":
            a, e = torch.tensor(g.a, dtype=torch.float64), torch.tensor(g.b, dtype=torch.float64)
            s = torch.linspace(0.0, 1.0, CAPSULE_SAMPLES, dtype=torch.float64)[:, None]
            pts, r = a + (e - a) * s, g.size[0]
        elif g.kind == "sphere":
            pts, r = torch.tensor([g.a], dtype=torch.float64), g.size[0]
        else:
            axes = [torch.linspace(-h, h, n, dtype=torch.float64) for h, n in zip(g.size, BOX_GRID)]
            grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            pts, r = grid + torch.tensor(g.a, dtype=torch.float64), 0.0
        bodies.append(torch.full((len(pts),), b, dtype=torch.long))
        points.append(pts)
        radii.append(torch.full((len(pts),), float(r), dtype=torch.float64))
    return torch.cat(bodies), torch.cat(points), torch.cat(radii)


def geom_samples() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(body index [S] long, point in the body frame [S, 3], radius [S]) of every humanoid geom, float64."""
    b, p, r = _samples()
    return b.clone(), p.clone(), r.clone()


def boxes_sdf(points: torch.Tensor, obj_pos: torch.Tensor, obj_quat: torch.Tensor, boxes: Sequence[BoxPrimitive]) -> torch.Tensor:
    """Signed distance (m, negative inside) of points [T, S, 3] to a union of boxes posed by obj_pos [T, 3], obj_quat [T, 4]."""
    rot = quat_to_matrix(obj_quat)  # [T, 3, 3], object -> world
    local = torch.einsum("tsi,tij->tsj", points - obj_pos[:, None, :], rot)  # R^T (p - pos)
    best = None
    for box in boxes:
        rb = quat_to_matrix(torch.tensor(box.quat_xyzw, dtype=points.dtype))
        p = (local - torch.tensor(box.center, dtype=points.dtype)) @ rb
        d = p.abs() - torch.tensor(box.half_extents, dtype=points.dtype)
        sdf = d.clamp_min(0.0).norm(dim=-1) + d.max(dim=-1).values.clamp_max(0.0)
        best = sdf if best is None else torch.minimum(best, sdf)
    return best


def _world_samples(body_pos: torch.Tensor, body_quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    bid, pts, rad = _samples()
    bid = bid.to(body_pos.device)
    rot = quat_to_matrix(body_quat)[:, bid]  # [T, S, 3, 3]
    return bid, body_pos[:, bid] + torch.einsum("tsij,sj->tsi", rot, pts.to(body_pos)), rad.to(body_pos)


def _per_body_min(bid: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    out = torch.full((d.shape[0], CLIP_ROBOT.num_bodies), float("inf"), dtype=d.dtype, device=d.device)
    return out.scatter_reduce(1, bid.expand_as(d), d, reduce="amin")


def body_floor_height(body_pos: torch.Tensor, body_quat: torch.Tensor) -> torch.Tensor:
    """Height (m) of each body's lowest geom point above the floor z = 0, [T, 52, 3], [T, 52, 4] -> [T, 52]."""
    bid, world, rad = _world_samples(body_pos, body_quat)
    return _per_body_min(bid, world[..., 2] - rad)


def body_object_distance(body_pos: torch.Tensor, body_quat: torch.Tensor, obj_pos: torch.Tensor, obj_quat: torch.Tensor,
                         boxes: Sequence[BoxPrimitive]) -> torch.Tensor:
    """Signed distance (m) of each body's geom to the object, body_pos [T, 52, 3], body_quat [T, 52, 4] -> [T, 52]."""
    bid, world, rad = _world_samples(body_pos, body_quat)
    return _per_body_min(bid, boxes_sdf(world, obj_pos, obj_quat, boxes) - rad)


def contact_labels(dist: torch.Tensor, threshold: float = CONTACT_DISTANCE) -> tuple[torch.Tensor, torch.Tensor]:
    """Labels [T, 52] in {-1, 0, 1} and the object flag [T] in {0, 1} from body distances [T, 52] (see module doc)."""
    labels = torch.full_like(dist, -1.0)
    labels[:, list(FOOT_IDS)] = 0.0
    for arm in (LEFT_ARM_IDS, RIGHT_ARM_IDS):
        ids = list(arm)
        touch = dist[:, ids] < threshold
        any_touch = touch.any(dim=1, keepdim=True)
        labels[:, ids] = torch.where(touch, 1.0, torch.where(any_touch, 0.0, -1.0)).to(dist.dtype)
    return labels, (labels == 1.0).any(dim=1).to(dist.dtype)
