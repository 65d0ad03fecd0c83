# SPDX-License-Identifier: MIT
"""Interaction graph (IG) between the humanoid and the object point cloud, as Warp kernels.

Two quantities (docs/task.md#interaction-graph; r_ig: #reward; IG termination: #terminations):

* ``nearest``: for each of the B bodies, ``ig_b = body_b - p*`` where ``p*`` is the object surface
  point nearest to the body (InterMimic's ``compute_sdf(body_pos, obj_points)``, which returns
  ``points1 - points2``: the vector points *from* the nearest object point *to* the body, as
  docs/task.md#interaction-graph says), in the world frame and rotated into the root's
  heading frame (yaw-only inverse of the root rotation, :func:`dreamwarp.rotations.heading_quat_inverse`).
* ``reward_terms``: over the K key bodies x P object points, ``ig_kn = key_k - objpt_n`` for the
  simulation and the reference state; weights ``w1 = 1/clamp(|ig|^2, 0.01)`` normalised over (k, n),
  ``w2`` the same for the reference; energy ``e = 0.5 * sum_kn |ig - ig_ref|^2 (w1 + w2)``; the
  termination ratios ``max_kn |ig - ig_ref| / clamp(|ig_ref|, 0.5)`` and the same with ``|ig|``.

Sizes: N worlds, B bodies (52), K key bodies (21), T object types, P points per type (padded, the
real count per type in ``counts``). The full pair tensor [N, K, P, 3] is 2.1 GB per state at
N = 8192, P = 1024, so ``reward_terms`` never stores it: one block of threads per world loops over
the points (each point transformed once per state), accumulates the four sums
``A1 = sum d^2 w1, S1 = sum w1, A2 = sum d^2 w2, S2 = sum w2`` and the two maxima of the squared
ratios, and reduces them across the block with Warp tile reductions. ``e = 0.5 (A1/S1 + A2/S2)``
follows exactly from the definition, so one pass suffices. ``pair_vectors`` gives the full tensor
for debugging at small N only (it refuses above ``max_debug_bytes``).

All outputs are preallocated Warp arrays exposed as torch views (zero copy); inputs are torch
tensors (float32 on the graph's device; strided views such as the simulator's ``body_pos`` are
fine) or Warp arrays. Launches go to torch's current CUDA stream; no host synchronisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
import warp as wp

from ._warp_io import as_wp, torch_stream, warp_device_of


@dataclass(frozen=True)
class InteractionGraphConfig:
    """Constants of the IG reward and termination, and kernel launch sizes."""

    weight_clamp: float = 0.01  # docs/task.md#reward: w = 1 / clamp(|ig|^2, min=0.01)
    ratio_clamp: float = 0.5  # docs/task.md#terminations: |ig - ig_ref| / clamp(|ig_ref|, min=0.5)
    block_dim: int = 256  # threads per world in the reduction kernel (GPU; Warp uses 1 on CPU)
    max_debug_bytes: int = 256 * 1024 * 1024  # pair_vectors refuses to allocate more than this


# --------------------------------------------------------------------------------------------- kernels


@wp.func
def _heading_inverse_rotate(q: wp.quat, v: wp.vec3) -> wp.vec3:
    """Rotate v by the inverse of q's heading (yaw of q's x axis about world z)."""
    fx = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    yaw = wp.atan2(fx[1], fx[0])
    c = wp.cos(yaw)
    s = wp.sin(yaw)
    return wp.vec3(c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])


@wp.kernel
def _nearest_point_kernel(
    body_pos: wp.array2d(dtype=wp.vec3),  # [N, B]
    root_quat: wp.array(dtype=wp.quat),  # [N]
    obj_pos: wp.array(dtype=wp.vec3),  # [N]
    obj_quat: wp.array(dtype=wp.quat),  # [N]
    obj_type: wp.array(dtype=wp.int32),  # [N]
    points: wp.array2d(dtype=wp.vec3),  # [T, P] object frame
    counts: wp.array(dtype=wp.int32),  # [T]
    out_world: wp.array2d(dtype=wp.vec3),  # [N, B]
    out_heading: wp.array2d(dtype=wp.vec3),  # [N, B]
    out_index: wp.array2d(dtype=wp.int32),  # [N, B]
):
    w, b = wp.tid()
    q = obj_quat[w]
    t = obj_pos[w]
    ty = obj_type[w]
    # distances are rotation invariant: search in the object frame, one transform per body
    local = wp.quat_rotate_inv(q, body_pos[w, b] - t)
    best = float(1.0e30)
    best_i = int(0)
    for n in range(counts[ty]):
        d = local - points[ty, n]
        d2 = wp.dot(d, d)
        if d2 < best:  # strict: the first minimum wins, as torch.argmin
            best = d2
            best_i = n
    v = body_pos[w, b] - (wp.quat_rotate(q, points[ty, best_i]) + t)
    out_world[w, b] = v
    out_heading[w, b] = _heading_inverse_rotate(root_quat[w], v)
    out_index[w, b] = best_i


@wp.kernel
def _reward_terms_kernel(
    body_pos: wp.array2d(dtype=wp.vec3),  # [N, B] simulation
    obj_pos: wp.array(dtype=wp.vec3),
    obj_quat: wp.array(dtype=wp.quat),
    ref_body_pos: wp.array2d(dtype=wp.vec3),  # [N, B] reference
    ref_obj_pos: wp.array(dtype=wp.vec3),
    ref_obj_quat: wp.array(dtype=wp.quat),
    obj_type: wp.array(dtype=wp.int32),
    points: wp.array2d(dtype=wp.vec3),
    counts: wp.array(dtype=wp.int32),
    key_ids: wp.array(dtype=wp.int32),  # [K]
    weight_clamp: float,
    ratio_clamp_sq: float,
    out_energy: wp.array(dtype=float),  # [N]
    out_ratio_ref: wp.array(dtype=float),  # [N] max |d| / clamp(|ig_ref|)
    out_ratio_sim: wp.array(dtype=float),  # [N] max |d| / clamp(|ig|)
):
    w, lane = wp.tid()
    ty = obj_type[w]
    q = obj_quat[w]
    t = obj_pos[w]
    qr = ref_obj_quat[w]
    tr = ref_obj_pos[w]
    a1 = float(0.0)
    s1 = float(0.0)
    a2 = float(0.0)
    s2 = float(0.0)
    m1 = float(0.0)
    m2 = float(0.0)
    num_keys = key_ids.shape[0]
    for n in range(lane, counts[ty], wp.block_dim()):
        p = points[ty, n]
        ps = wp.quat_rotate(q, p) + t
        pr = wp.quat_rotate(qr, p) + tr
        for k in range(num_keys):
            kb = key_ids[k]
            ig = body_pos[w, kb] - ps
            igr = ref_body_pos[w, kb] - pr
            d = ig - igr
            d2 = wp.dot(d, d)
            g2 = wp.dot(ig, ig)
            r2 = wp.dot(igr, igr)
            w1 = 1.0 / wp.max(g2, weight_clamp)
            w2 = 1.0 / wp.max(r2, weight_clamp)
            a1 += d2 * w1
            s1 += w1
            a2 += d2 * w2
            s2 += w2
            m1 = wp.max(m1, d2 / wp.max(r2, ratio_clamp_sq))
            m2 = wp.max(m2, d2 / wp.max(g2, ratio_clamp_sq))
    ta1 = wp.tile_sum(wp.tile(a1))
    ts1 = wp.tile_sum(wp.tile(s1))
    ta2 = wp.tile_sum(wp.tile(a2))
    ts2 = wp.tile_sum(wp.tile(s2))
    tm1 = wp.tile_max(wp.tile(m1))
    tm2 = wp.tile_max(wp.tile(m2))
    if lane == 0:
        out_energy[w] = 0.5 * (ta1[0] / ts1[0] + ta2[0] / ts2[0])
        out_ratio_ref[w] = wp.sqrt(tm1[0])
        out_ratio_sim[w] = wp.sqrt(tm2[0])


@wp.kernel
def _pair_vectors_kernel(
    body_pos: wp.array2d(dtype=wp.vec3),
    obj_pos: wp.array(dtype=wp.vec3),
    obj_quat: wp.array(dtype=wp.quat),
    obj_type: wp.array(dtype=wp.int32),
    points: wp.array2d(dtype=wp.vec3),
    counts: wp.array(dtype=wp.int32),
    key_ids: wp.array(dtype=wp.int32),
    out: wp.array3d(dtype=wp.vec3),  # [N, K, P]; padded points (n >= count) give zero
):
    w, k, n = wp.tid()
    ty = obj_type[w]
    if n >= counts[ty]:
        out[w, k, n] = wp.vec3(0.0)
        return
    p = wp.quat_rotate(obj_quat[w], points[ty, n]) + obj_pos[w]
    out[w, k, n] = body_pos[w, key_ids[k]] - p


# --------------------------------------------------------------------------------------------- API


@dataclass
class ObjectPoints:
    """Surface point clouds of T object types, padded to one P: ``points`` [T, P, 3] (object frame,
    m), ``counts`` [T] (real points per type; the rest is padding, never read)."""

    points: torch.Tensor
    counts: torch.Tensor

    @staticmethod
    def from_list(clouds: Sequence[np.ndarray | torch.Tensor], device: str | torch.device = "cpu") -> "ObjectPoints":
        """Pad a list of [P_t, 3] clouds (one per object type) to [T, max P_t, 3]."""
        if len(clouds) == 0:
            raise ValueError("ObjectPoints needs at least one object type")
        arrs = [torch.as_tensor(np.asarray(c, dtype=np.float32)) for c in clouds]
        for i, a in enumerate(arrs):
            if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0:
                raise ValueError(f"object type {i}: points must be [P, 3] with P >= 1, got {tuple(a.shape)}")
            if not torch.isfinite(a).all():
                raise ValueError(f"object type {i}: points contain NaN or inf")
        p = max(a.shape[0] for a in arrs)
        out = torch.zeros(len(arrs), p, 3, dtype=torch.float32)
        for i, a in enumerate(arrs):
            out[i, : a.shape[0]] = a
        counts = torch.tensor([a.shape[0] for a in arrs], dtype=torch.int32)
        return ObjectPoints(out.to(device), counts.to(device))


class InteractionGraph:
    """IG features for N worlds against T object types (see the module docstring).

    Args:
        num_worlds: N.
        object_points: the point clouds of all object types.
        num_bodies: B, bodies per humanoid (the robot's: 52 for SMPL-X).
        key_body_ids: K body indices (0..B-1) for the reward/termination pairs (the robot's key bodies,
            ``RobotSpec.key_body_ids``: 21 for SMPL-X).
        device: Warp/torch device ("cpu", "cuda:0").
        cfg: constants and launch sizes.

    Per-world object type: :meth:`set_object_types` (default 0). Outputs (torch views, overwritten in
    place by each call): ``ig_world`` [N, B, 3], ``ig_heading`` [N, B, 3], ``nearest_index`` [N, B]
    (int32), ``energy`` [N], ``ratio_ref`` [N], ``ratio_sim`` [N].
    """

    def __init__(
        self,
        num_worlds: int,
        object_points: ObjectPoints,
        *,
        num_bodies: int,
        key_body_ids: Sequence[int],
        device: str = "cpu",
        cfg: InteractionGraphConfig | None = None,
    ) -> None:
        if num_worlds <= 0:
            raise ValueError(f"num_worlds must be positive, got {num_worlds}")
        keys = [int(k) for k in key_body_ids]
        if not keys or min(keys) < 0 or max(keys) >= num_bodies:
            raise ValueError(f"key_body_ids must be non-empty and lie in [0, {num_bodies}), got {keys}")
        pts, counts = object_points.points, object_points.counts
        if pts.ndim != 3 or pts.shape[2] != 3 or counts.shape != (pts.shape[0],):
            raise ValueError(f"object points must be [T, P, 3] with counts [T], got {tuple(pts.shape)}, {tuple(counts.shape)}")
        if int(counts.min()) < 1 or int(counts.max()) > pts.shape[1]:
            raise ValueError(f"object point counts must lie in [1, {pts.shape[1]}], got {counts.tolist()}")
        self.cfg = cfg or InteractionGraphConfig()
        self.num_worlds = num_worlds
        self.num_bodies = num_bodies
        self.num_types = pts.shape[0]
        self.device = str(device)
        self._wdev = warp_device_of(self.device)
        tdev = torch.device(self.device)
        self.points = pts.to(tdev, torch.float32).contiguous()
        self.counts = counts.to(tdev, torch.int32).contiguous()
        self.key_ids = torch.tensor(keys, dtype=torch.int32, device=tdev)
        self._points_wp = wp.from_torch(self.points, dtype=wp.vec3)
        self._counts_wp = wp.from_torch(self.counts)
        self._key_ids_wp = wp.from_torch(self.key_ids)

        self._obj_type = wp.zeros(num_worlds, dtype=wp.int32, device=self._wdev)
        self._ig_world = wp.zeros((num_worlds, num_bodies), dtype=wp.vec3, device=self._wdev)
        self._ig_heading = wp.zeros((num_worlds, num_bodies), dtype=wp.vec3, device=self._wdev)
        self._nearest_index = wp.zeros((num_worlds, num_bodies), dtype=wp.int32, device=self._wdev)
        self._energy = wp.zeros(num_worlds, dtype=float, device=self._wdev)
        self._ratio_ref = wp.zeros(num_worlds, dtype=float, device=self._wdev)
        self._ratio_sim = wp.zeros(num_worlds, dtype=float, device=self._wdev)
        self.object_type = wp.to_torch(self._obj_type)
        self.ig_world = wp.to_torch(self._ig_world)
        self.ig_heading = wp.to_torch(self._ig_heading)
        self.nearest_index = wp.to_torch(self._nearest_index)
        self.energy = wp.to_torch(self._energy)
        self.ratio_ref = wp.to_torch(self._ratio_ref)
        self.ratio_sim = wp.to_torch(self._ratio_sim)

    # ----------------------------------------------------------------------------------------- setup

    def set_object_types(self, object_type: torch.Tensor | Sequence[int]) -> None:
        """Object-type index per world [N] (into the point clouds). Checked here, once, not per step."""
        t = torch.as_tensor(object_type, device=self.object_type.device).to(torch.int32)
        if t.shape != (self.num_worlds,):
            raise ValueError(f"object_type must be [{self.num_worlds}], got {tuple(t.shape)}")
        if int(t.min()) < 0 or int(t.max()) >= self.num_types:
            raise ValueError(f"object_type values must lie in [0, {self.num_types}), got {t.unique().tolist()}")
        self.object_type.copy_(t)

    def buffer_bytes(self) -> int:
        """Bytes of all device buffers this object holds (inputs excluded): O(N B + T P)."""
        tensors = [self.points, self.counts, self.key_ids, self.object_type, self.ig_world, self.ig_heading,
                   self.nearest_index, self.energy, self.ratio_ref, self.ratio_sim]
        return sum(t.numel() * t.element_size() for t in tensors)

    # ----------------------------------------------------------------------------------------- compute

    def nearest(
        self,
        body_pos: torch.Tensor,
        root_quat: torch.Tensor,
        obj_pos: torch.Tensor,
        obj_quat: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Body -> nearest object point vectors: ``(ig_world [N, B, 3], ig_heading [N, B, 3])``.

        body_pos [N, B, 3], root_quat [N, 4] (xyzw), obj_pos [N, 3], obj_quat [N, 4] (xyzw).
        """
        n, b = self.num_worlds, self.num_bodies
        with torch_stream(self._wdev):
            wp.launch(
                _nearest_point_kernel,
                dim=(n, b),
                inputs=[
                    as_wp(body_pos, wp.vec3, (n, b), "body_pos", self.device),
                    as_wp(root_quat, wp.quat, (n,), "root_quat", self.device),
                    as_wp(obj_pos, wp.vec3, (n,), "obj_pos", self.device),
                    as_wp(obj_quat, wp.quat, (n,), "obj_quat", self.device),
                    self._obj_type,
                    self._points_wp,
                    self._counts_wp,
                ],
                outputs=[self._ig_world, self._ig_heading, self._nearest_index],
                device=self._wdev,
            )
        return self.ig_world, self.ig_heading

    def reward_terms(
        self,
        body_pos: torch.Tensor,
        obj_pos: torch.Tensor,
        obj_quat: torch.Tensor,
        ref_body_pos: torch.Tensor,
        ref_obj_pos: torch.Tensor,
        ref_obj_quat: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """IG energy and termination ratios: ``(energy [N], ratio_ref [N], ratio_sim [N])``.

        ``r_ig = exp(-ig_weight * energy)`` (D.3); terminate when either ratio exceeds 2 (D.4).
        body_pos / ref_body_pos [N, B, 3] (all bodies; the key bodies are picked here),
        obj_pos / ref_obj_pos [N, 3], obj_quat / ref_obj_quat [N, 4].
        """
        n, b = self.num_worlds, self.num_bodies
        dev = self.device
        with torch_stream(self._wdev):
            wp.launch_tiled(
                _reward_terms_kernel,
                dim=[n],
                inputs=[
                    as_wp(body_pos, wp.vec3, (n, b), "body_pos", dev),
                    as_wp(obj_pos, wp.vec3, (n,), "obj_pos", dev),
                    as_wp(obj_quat, wp.quat, (n,), "obj_quat", dev),
                    as_wp(ref_body_pos, wp.vec3, (n, b), "ref_body_pos", dev),
                    as_wp(ref_obj_pos, wp.vec3, (n,), "ref_obj_pos", dev),
                    as_wp(ref_obj_quat, wp.quat, (n,), "ref_obj_quat", dev),
                    self._obj_type,
                    self._points_wp,
                    self._counts_wp,
                    self._key_ids_wp,
                    float(self.cfg.weight_clamp),
                    float(self.cfg.ratio_clamp) ** 2,
                ],
                outputs=[self._energy, self._ratio_ref, self._ratio_sim],
                block_dim=self.cfg.block_dim,
                device=self._wdev,
            )
        return self.energy, self.ratio_ref, self.ratio_sim

    def pair_vectors(self, body_pos: torch.Tensor, obj_pos: torch.Tensor, obj_quat: torch.Tensor) -> torch.Tensor:
        """Debug only: the full ``ig_kn = key_k - objpt_n`` tensor [N, K, P, 3] (zero at padded points).

        Allocates a new tensor each call; raises ValueError above ``cfg.max_debug_bytes``.
        """
        n, b = self.num_worlds, self.num_bodies
        k, p = self.key_ids.shape[0], self.points.shape[1]
        nbytes = n * k * p * 3 * 4
        if nbytes > self.cfg.max_debug_bytes:
            raise ValueError(
                f"pair_vectors would allocate {nbytes / 2**20:.0f} MiB for N={n}, K={k}, P={p} "
                f"(limit cfg.max_debug_bytes = {self.cfg.max_debug_bytes / 2**20:.0f} MiB); use reward_terms()"
            )
        with torch_stream(self._wdev):
            out = wp.zeros((n, k, p), dtype=wp.vec3, device=self._wdev)
            wp.launch(
                _pair_vectors_kernel,
                dim=(n, k, p),
                inputs=[
                    as_wp(body_pos, wp.vec3, (n, b), "body_pos", self.device),
                    as_wp(obj_pos, wp.vec3, (n,), "obj_pos", self.device),
                    as_wp(obj_quat, wp.quat, (n,), "obj_quat", self.device),
                    self._obj_type,
                    self._points_wp,
                    self._counts_wp,
                    self._key_ids_wp,
                ],
                outputs=[out],
                device=self._wdev,
            )
        return wp.to_torch(out)
