# SPDX-License-Identifier: MIT
"""Batched depth + segmentation camera on a humanoid body, by ray casting a Newton scene.

DreamMimic's camera (docs/task.md#image): an Isaac Gym camera sensor on the **Pelvis**, local offset
(0.1, 0, 0) m + U(+-0.01) per axis, pitch U(+-0.087) rad per world (drawn once per world and
stored: :meth:`DepthCamera.resample_jitter`), looking along the body's local +x with +z up,
80 x 60 pixels (W x H), 110 deg horizontal field of view, square pixels (focal length
f = (W / 2) / tan(hfov / 2) for both axes), one ray through each pixel centre.

Per frame, four launches: (1) the camera pose of each world, ``body_q[mount] * X_offset``;
(2) one thread per (world, shape) (the world's own shapes plus the global ground) moves the shape
into the camera frame and tests its bounding sphere against the frustum of each 8 x 4-pixel tile
of the image, appending it to the lists of the tiles it may cover (a closed analytic shape that
contains the camera is dropped: it shows no front face); (3) one thread per ray, tile-major (the
32 rays of a tile are consecutive threads, one GPU warp, sharing the tile's short list), tests
the listed shapes (bounding-sphere rejection against the ray and the current best hit, then the
exact test of :mod:`ray_shapes`: analytic sphere, capsule, box, cylinder, plane;
``wp.mesh_query_ray`` for MESH / CONVEX_MESH shapes, rendered from their mesh as given, as
Newton's SensorCamera does). Only front faces count, so the pelvis sphere that contains the
camera is invisible, as with Isaac Gym's rasteriser. (4) post-processing and resize
(:mod:`image_resize`).

Depth (G.5). Isaac Gym's IMAGE_DEPTH is minus the distance along the camera's view axis (the
perpendicular z-depth of the rasteriser's depth buffer, not the ray length); ``depth_raw`` holds
that distance, +inf for a miss. DreamMimic then clamps Gym's value below at -2, sets values
> -0.15 to 0, negates and divides by 2, which on the distance z reads
``0 if z < 0.15 else min(z, 2) / 2``: in [0.075, 1], misses and far pixels 1, too-near pixels 0.

Segmentation (G.5): ground 0, humanoid 1, object 2 + object-type index, a miss 0 (Gym's
background); ``seg_raw`` [N, H, W]. The world model's second channel is ``mask = seg >= 2``.

Resize (G.5: torchvision ``Resize((32, 32))`` on both channels): for a tensor that is
``F.interpolate(x, (32, 32), mode="bilinear", align_corners=False, antialias=True)``, i.e. a
separable triangle filter stretched by the scale factor (2.5 in x, 1.875 in y). The kernel uses
PyTorch's taps and weights (:func:`image_resize.aa_bilinear_taps`) on the processed depth and
on the 0/1 mask, giving ``image`` [N, 2, 32, 32] = (depth, mask) in [0, 1]. The segmentation ids
at 32 x 32 (``seg``) are sampled nearest-exact (pixel centre, ``mode="nearest-exact"``).

Outputs are torch views of preallocated Warp arrays; ``render`` does not synchronise the host and
launches on torch's current CUDA stream (:func:`_warp_io.torch_stream`), so it is ordered after
the simulator's step (which fences that stream) and before the torch code that reads the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from ._warp_io import torch_stream
from .contact_features import CAT_HUMANOID, CAT_OBJECT, shape_table
from .image_resize import ImageReducer
from .ray_shapes import SUPPORTED_TYPES, origin_inside, ray_shape

SEG_GROUND = wp.constant(0)  # docs/task.md#image segmentation ids (a miss is 0 too: Gym's background)
SEG_HUMANOID = wp.constant(1)
SEG_OBJECT = wp.constant(2)  # + object-type index

_FLAG_VISIBLE = 1  # newton.ShapeFlags
_FLAG_COLLIDE_SHAPES = 2


@dataclass(frozen=True)
class DepthCameraConfig:
    """Camera constants; defaults are DreamMimic's (docs/task.md#image)."""

    width: int = 80  # G.5: 80 x 60 (W x H)
    height: int = 60
    hfov_deg: float = 110.0  # G.5: horizontal field of view
    out_width: int = 32  # G.5: resized to 32 x 32
    out_height: int = 32
    mount_body: int = 0  # G.5: Pelvis (index into the humanoid's bodies)
    offset: tuple[float, float, float] = (0.1, 0.0, 0.0)  # G.5: local offset (m)
    offset_jitter: float = 0.01  # G.5: + U(+-0.01) per axis, per world
    pitch_rad: float = 0.0  # G.5: Euler (0, 0, 0)
    pitch_jitter_rad: float = 0.087  # G.5: pitch + U(+-0.087), per world
    near_m: float = 0.15  # G.5: nearer than 0.15 m -> 0
    far_m: float = 2.0  # G.5: clamp at 2 m, divide by 2
    shapes: str = "collision"  # render shapes with the "collision" or the "visible" flag
    write_shape_index: bool = False  # also keep the hit shape index per pixel (shape_raw)
    tile_width: int = 8  # pixels per culling tile (8 x 4 = one GPU warp of rays)
    tile_height: int = 4


# ------------------------------------------------------------------------------------------ kernels


@wp.kernel
def _camera_pose_kernel(
    body_q: wp.array(dtype=wp.transform),
    mount: wp.array(dtype=wp.int32),
    offset: wp.vec3,
    pitch: float,
    jitter_offset: wp.array(dtype=wp.vec3),
    jitter_pitch: wp.array(dtype=float),
    out: wp.array(dtype=wp.transform),
):
    w = wp.tid()
    q = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), pitch + jitter_pitch[w])
    out[w] = wp.transform_multiply(body_q[mount[w]], wp.transform(offset + jitter_offset[w], q))


@wp.kernel
def _prepare_shapes_kernel(
    body_q: wp.array(dtype=wp.transform),
    cam: wp.array(dtype=wp.transform),
    world_shapes: wp.array2d(dtype=wp.int32),  # [N, S] shape ids, -1 padding
    shape_body: wp.array(dtype=wp.int32),
    shape_xf: wp.array(dtype=wp.transform),
    shape_type: wp.array(dtype=wp.int32),
    shape_scale: wp.array(dtype=wp.vec3),
    bound_center: wp.array(dtype=wp.vec3),  # [shape] bounding-sphere centre, shape frame
    bound_radius: wp.array(dtype=float),  # [shape] radius, < 0: unbounded (plane)
    tile_planes: wp.array2d(dtype=wp.vec3),  # [T, 4] inward unit normals of each tile's frustum
    rot: wp.array2d(dtype=wp.mat33),  # out [N, S]: camera -> shape rotation
    origin: wp.array2d(dtype=wp.vec3),  # out [N, S]: camera origin in the shape frame
    center: wp.array2d(dtype=wp.vec3),  # out [N, S]: bounding centre in the camera frame
    tile_count: wp.array2d(dtype=wp.int32),  # out [N, T], zeroed before
    tile_vis: wp.array3d(dtype=wp.int32),  # out [N, T, S]: slots that may be seen in the tile
):
    w, j = wp.tid()
    s = world_shapes[w, j]
    if s < 0:
        return
    b = shape_body[s]
    x_ws = shape_xf[s]
    if b >= 0:
        x_ws = wp.transform_multiply(body_q[b], x_ws)
    x_cs = wp.transform_multiply(wp.transform_inverse(cam[w]), x_ws)
    r_cs = wp.quat_to_matrix(wp.transform_get_rotation(x_cs))
    p_cs = wp.transform_get_translation(x_cs)
    rt = wp.transpose(r_cs)
    o = -(rt * p_cs)
    c = p_cs + r_cs * bound_center[s]
    rot[w, j] = rt
    origin[w, j] = o
    center[w, j] = c
    r = bound_radius[s]
    if r < 0.0:
        if o[2] <= 0.0:
            return  # a plane is seen from its front (+z) side only
    else:
        if c[0] + r <= 0.0 or origin_inside(shape_type[s], o, shape_scale[s]):
            return  # behind the camera, or around it (front faces only: nothing to see)
    for t in range(tile_planes.shape[0]):
        seen = True
        if r >= 0.0:
            for i in range(4):
                if wp.dot(tile_planes[t, i], c) < -r:
                    seen = False
        if seen:
            k = wp.atomic_add(tile_count, w, t, 1)
            tile_vis[w, t, k] = j


@wp.kernel
def _raycast_kernel(
    dirs: wp.array(dtype=wp.vec3),  # [H*W] unit ray directions, camera frame
    forward: wp.array(dtype=float),  # [H*W] x component of dirs (z-depth = t * forward)
    width: int,
    height: int,
    tile_w: int,
    tile_h: int,
    tiles_x: int,
    world_shapes: wp.array2d(dtype=wp.int32),
    shape_type: wp.array(dtype=wp.int32),
    shape_scale: wp.array(dtype=wp.vec3),
    shape_mesh: wp.array(dtype=wp.uint64),
    shape_cat: wp.array(dtype=wp.int32),
    bound_radius: wp.array(dtype=float),
    rot: wp.array2d(dtype=wp.mat33),
    origin: wp.array2d(dtype=wp.vec3),
    center: wp.array2d(dtype=wp.vec3),
    tile_count: wp.array2d(dtype=wp.int32),
    tile_vis: wp.array3d(dtype=wp.int32),
    obj_type: wp.array(dtype=wp.int32),
    write_shape: int,
    depth_raw: wp.array3d(dtype=float),  # out [N, H, W] z-depth (m), inf = miss
    seg_raw: wp.array3d(dtype=wp.int32),  # out [N, H, W]
    shape_raw: wp.array3d(dtype=wp.int32),  # out [N, H, W] hit shape id, -1 = miss (if write_shape)
):
    w, idx = wp.tid()
    # tile-major pixel order: the tile_w x tile_h pixels of one tile are consecutive threads
    per_tile = tile_w * tile_h
    t = idx // per_tile
    within = idx - t * per_tile
    ty = t // tiles_x
    x = (t - ty * tiles_x) * tile_w + within % tile_w
    y = ty * tile_h + within // tile_w
    if x >= width or y >= height:
        return
    pix = y * width + x
    d = dirs[pix]
    best = float(1.0e30)
    best_s = int(-1)
    for k in range(tile_count[w, t]):
        j = tile_vis[w, t, k]
        s = world_shapes[w, j]
        r = bound_radius[s]
        if r >= 0.0:
            c = center[w, j]
            tc = wp.dot(c, d)
            if tc + r < 0.0 or tc - r > best:
                continue
            if wp.dot(c, c) - tc * tc > r * r:
                continue
        hit = ray_shape(shape_type[s], origin[w, j], rot[w, j] * d, shape_scale[s], shape_mesh[s], best)
        if hit >= 0.0 and (hit < best or (hit == best and s < best_s)):
            best = hit
            best_s = s
    seg = int(SEG_GROUND)
    if best_s >= 0:
        depth_raw[w, y, x] = best * forward[pix]
        cat = shape_cat[best_s]
        if cat == CAT_HUMANOID:
            seg = int(SEG_HUMANOID)
        elif cat == CAT_OBJECT:
            seg = int(SEG_OBJECT) + obj_type[w]
    else:
        depth_raw[w, y, x] = wp.inf
    seg_raw[w, y, x] = seg
    if write_shape != 0:
        shape_raw[w, y, x] = best_s


@wp.kernel
def _newton_transform_kernel(cam: wp.array(dtype=wp.transform), fix: wp.quat, out: wp.array(dtype=wp.transformf)):
    w = wp.tid()
    x = cam[w]
    out[w] = wp.transformf(wp.transform_get_translation(x), wp.transform_get_rotation(x) * fix)


# ------------------------------------------------------------------------------------------ host side


def pixel_directions(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """Unit ray directions [H * W, 3] in the camera frame (x forward, y left, z up), row-major from
    the top-left pixel, through pixel centres, square pixels."""
    f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)
    u = (np.arange(width) + 0.5 - 0.5 * width) / f
    v = (np.arange(height) + 0.5 - 0.5 * height) / f
    vv, uu = np.meshgrid(v, u, indexing="ij")
    d = np.stack([np.ones_like(uu), -uu, -vv], axis=-1).reshape(-1, 3)
    return (d / np.linalg.norm(d, axis=-1, keepdims=True)).astype(np.float32)


def tile_planes(width: int, height: int, hfov_deg: float, tile_w: int, tile_h: int) -> np.ndarray:
    """Inward unit normals [T, 4, 3] of each tile's frustum side planes (camera frame, through the
    origin): a point p lies in tile t's pyramid when ``a . p >= 0`` for its four normals a. Tiles
    are row-major, ceil(W / tile_w) per row; pixel edges bound them."""
    f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)
    tx, ty = -(-width // tile_w), -(-height // tile_h)
    out = np.zeros((tx * ty, 4, 3), np.float64)
    for j in range(ty):
        v0, v1 = (j * tile_h - 0.5 * height) / f, (min((j + 1) * tile_h, height) - 0.5 * height) / f
        for i in range(tx):
            u0, u1 = (i * tile_w - 0.5 * width) / f, (min((i + 1) * tile_w, width) - 0.5 * width) / f
            # ray (1, -u, -v): y/x in [-u1, -u0], z/x in [-v1, -v0]
            out[j * tx + i] = [(-u0, -1.0, 0.0), (u1, 1.0, 0.0), (-v0, 0.0, -1.0), (v1, 0.0, 1.0)]
    return (out / np.linalg.norm(out, axis=-1, keepdims=True)).astype(np.float32)


def _bounds(model, shapes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding sphere (centre in the shape frame, radius; -1 = unbounded) of each listed shape."""
    types = model.shape_type.numpy()
    scales = model.shape_scale.numpy().astype(np.float64)
    ptrs = model.shape_source_ptr.numpy()
    centers = np.zeros((model.shape_count, 3), np.float32)
    radii = np.zeros(model.shape_count, np.float32)
    t, sc = types[shapes], scales[shapes]
    r = np.zeros(len(shapes))
    finite = (sc[:, 0] > 0) & (sc[:, 1] > 0)
    r = np.where(t == 1, np.where(finite, 0.5 * np.hypot(sc[:, 0], sc[:, 1]), -1.0), r)  # plane
    r = np.where(t == 3, sc[:, 0], r)  # sphere
    r = np.where(t == 4, sc[:, 0] + sc[:, 1], r)  # capsule
    r = np.where(t == 6, np.hypot(sc[:, 0], sc[:, 1]), r)  # cylinder
    r = np.where(t == 7, np.linalg.norm(sc, axis=1), r)  # box
    radii[shapes] = r
    cache: dict[tuple, tuple[np.ndarray, float]] = {}  # replicated worlds share their meshes
    for s in shapes[(t == 8) | (t == 10)]:
        src = model.shape_source[s]
        if src is None or int(ptrs[s]) == 0:
            raise ValueError(f"shape {s} ({model.shape_label[s]}) is a mesh without a finalized wp.Mesh")
        key = (int(ptrs[s]), tuple(scales[s]))
        if key not in cache:
            v = np.asarray(src.vertices, np.float64) * scales[s]
            c = 0.5 * (v.min(0) + v.max(0))
            cache[key] = (c, float(np.linalg.norm(v - c, axis=1).max()) * (1.0 + 1e-5) + 1e-6)
        centers[s], radii[s] = cache[key]
    return centers, radii


def _world_table(n: int, chosen: np.ndarray, shape_world: np.ndarray) -> np.ndarray:
    """[N, S] shape ids per world: its own shapes, then the global ones (world -1); -1 padding."""
    sw = shape_world[chosen]
    glob = chosen[sw == -1]
    own = chosen[(sw >= 0) & (sw < n)]
    own_w = shape_world[own]
    order = np.argsort(own_w, kind="stable")
    own, own_w = own[order], own_w[order]
    counts = np.bincount(own_w, minlength=n)[:n]
    smax = max(1, int(counts.max(initial=0)) + len(glob))
    table = np.full((n, smax), -1, np.int32)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(own)) - starts[own_w]
    table[own_w, rank] = own
    table[np.arange(n)[:, None], counts[:, None] + np.arange(len(glob))[None, :]] = glob[None, :]
    return table


class DepthCamera:
    """The body-mounted depth + segmentation camera of N worlds of a Newton model.

    Args:
        model: the finalized Newton model (any mix of plane, sphere, capsule, cylinder, box, mesh,
            convex-mesh shapes; other types among the rendered shapes raise ValueError).
        humanoid_bodies: [N, B] global body indices of each world's humanoid (segment 1; the
            camera is on body ``cfg.mount_body`` of it).
        object_body: [N] global body index of each world's object (segment 2 + type), -1 = none.
        cfg: camera constants. seed: RNG seed of the per-world jitter.

    Outputs (torch views, overwritten by :meth:`render`): ``image`` [N, 2, Ho, Wo] (depth, mask),
    ``seg`` [N, Ho, Wo] int32, ``depth_raw`` [N, H, W] (m, inf = miss), ``seg_raw`` [N, H, W]
    int32, ``shape_raw`` [N, H, W] int32 (hit shape, -1 = miss; only if cfg.write_shape_index),
    ``jitter_offset`` [N, 3], ``jitter_pitch`` [N]. ``camera_xf`` holds the camera poses.
    """

    def __init__(self, model, humanoid_bodies: torch.Tensor, object_body: torch.Tensor,
                 cfg: DepthCameraConfig | None = None, seed: int = 0) -> None:
        self.cfg = cfg = cfg or DepthCameraConfig()
        if cfg.shapes not in ("collision", "visible"):
            raise ValueError(f"cfg.shapes must be 'collision' or 'visible', got {cfg.shapes!r}")
        if not 0.0 < cfg.hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must lie in (0, 180), got {cfg.hfov_deg}")
        self.model = model
        dev = model.device
        self.device = str(dev)
        hb = torch.as_tensor(humanoid_bodies).long()
        n = hb.shape[0]
        if not 0 <= cfg.mount_body < hb.shape[1]:
            raise ValueError(f"mount_body {cfg.mount_body} is not a humanoid body index (B = {hb.shape[1]})")
        self.num_worlds = n
        cat, _, _ = shape_table(model, hb, object_body)

        # rendered shapes per world: the world's own plus the global ones (world -1)
        flag = _FLAG_COLLIDE_SHAPES if cfg.shapes == "collision" else _FLAG_VISIBLE
        flags = model.shape_flags.numpy()
        types = model.shape_type.numpy()
        sworld = model.shape_world.numpy()
        chosen = np.nonzero(flags & flag)[0]
        scales = model.shape_scale.numpy()
        bad = [s for s in chosen if int(types[s]) not in SUPPORTED_TYPES or (int(types[s]) == 6 and scales[s][2] > 0)]
        if bad:
            raise ValueError(f"unsupported shape types for rendering: "
                             f"{[(model.shape_label[s], int(types[s])) for s in bad]} (supported: {SUPPORTED_TYPES}; no barrel cylinders)")
        # the humanoid bodies of world row w must live in Newton world w (or in the global world -1
        # of a model built without worlds)
        bw = bw_h = model.body_world.numpy()[hb.numpy()]
        if not ((bw_h == np.arange(n)[:, None]) | (bw == -1)).all():
            raise ValueError("humanoid_bodies row w must hold bodies of Newton world w")
        table = _world_table(n, chosen, sworld)
        self.max_shapes = smax = table.shape[1]
        centers, radii = _bounds(model, chosen)

        # one-time tables on the device
        self._world_shapes = wp.array(table, dtype=wp.int32, device=dev)
        self._shape_cat = wp.array(cat, dtype=wp.int32, device=dev)
        self._bound_center = wp.array(centers, dtype=wp.vec3, device=dev)
        self._bound_radius = wp.array(radii, dtype=float, device=dev)
        self._mount = wp.array(hb[:, cfg.mount_body].numpy().astype(np.int32), dtype=wp.int32, device=dev)
        dirs = pixel_directions(cfg.width, cfg.height, cfg.hfov_deg)
        self._dirs = wp.array(dirs, dtype=wp.vec3, device=dev)
        self._forward = wp.array(dirs[:, 0].copy(), dtype=float, device=dev)
        if cfg.tile_width < 1 or cfg.tile_height < 1:
            raise ValueError(f"tile sizes must be >= 1, got {cfg.tile_width} x {cfg.tile_height}")
        self._tiles_x = -(-cfg.width // cfg.tile_width)
        self.num_tiles = self._tiles_x * -(-cfg.height // cfg.tile_height)
        planes = tile_planes(cfg.width, cfg.height, cfg.hfov_deg, cfg.tile_width, cfg.tile_height)
        self._tile_planes = wp.array(planes, dtype=wp.vec3, device=dev)
        self._reducer = ImageReducer(cfg.height, cfg.width, cfg.out_height, cfg.out_width, cfg.near_m, cfg.far_m, dev)

        # per-frame scratch and outputs
        self._rot = wp.zeros((n, smax), dtype=wp.mat33, device=dev)
        self._origin = wp.zeros((n, smax), dtype=wp.vec3, device=dev)
        self._center = wp.zeros((n, smax), dtype=wp.vec3, device=dev)
        self._tile_count = wp.zeros((n, self.num_tiles), dtype=wp.int32, device=dev)
        self._tile_vis = wp.zeros((n, self.num_tiles, smax), dtype=wp.int32, device=dev)
        self.camera_xf = wp.zeros(n, dtype=wp.transform, device=dev)
        self._obj_type = wp.zeros(n, dtype=wp.int32, device=dev)
        self._jit_off = wp.zeros(n, dtype=wp.vec3, device=dev)
        self._jit_pitch = wp.zeros(n, dtype=float, device=dev)
        self._depth_raw = wp.zeros((n, cfg.height, cfg.width), dtype=float, device=dev)
        self._seg_raw = wp.zeros((n, cfg.height, cfg.width), dtype=wp.int32, device=dev)
        shape_dims = (n, cfg.height, cfg.width) if cfg.write_shape_index else (1, 1, 1)
        self._shape_raw = wp.full(shape_dims, -1, dtype=wp.int32, device=dev)
        self._image = wp.zeros((n, 2, cfg.out_height, cfg.out_width), dtype=float, device=dev)
        self._seg = wp.zeros((n, cfg.out_height, cfg.out_width), dtype=wp.int32, device=dev)
        t = wp.to_torch
        self.object_type, self.jitter_offset, self.jitter_pitch = t(self._obj_type), t(self._jit_off), t(self._jit_pitch)
        self.depth_raw, self.seg_raw, self.image, self.seg = t(self._depth_raw), t(self._seg_raw), t(self._image), t(self._seg)
        self.shape_raw = t(self._shape_raw) if cfg.write_shape_index else None
        self._generator = torch.Generator(device=self.jitter_pitch.device).manual_seed(seed)
        self.resample_jitter()

    # -------------------------------------------------------------------------------------- setup

    def set_object_types(self, object_type: torch.Tensor) -> None:
        """Object-type index per world [N] (segment id 2 + type)."""
        t = torch.as_tensor(object_type, device=self.object_type.device).to(torch.int32)
        if t.shape != (self.num_worlds,) or int(t.min()) < 0:
            raise ValueError(f"object_type must be [{self.num_worlds}] non-negative ints, got {tuple(t.shape)}")
        self.object_type.copy_(t)

    def resample_jitter(self, env_ids: torch.Tensor | None = None) -> None:
        """Draw the per-world offset (U +-offset_jitter per axis) and pitch (U +-pitch_jitter) jitter."""
        ids = torch.arange(self.num_worlds, device=self.jitter_pitch.device) if env_ids is None else env_ids
        g, k = self._generator, ids.shape[0]
        dev = self.jitter_pitch.device
        self.jitter_offset[ids] = (torch.rand(k, 3, generator=g, device=dev) * 2 - 1) * self.cfg.offset_jitter
        self.jitter_pitch[ids] = (torch.rand(k, generator=g, device=dev) * 2 - 1) * self.cfg.pitch_jitter_rad

    def resample_jitter_where(self, mask: torch.Tensor) -> None:
        """Redraw the jitter of the worlds where ``mask`` [N] (bool) is set and keep the others' (no host sync).

        The draws are those of :meth:`resample_jitter` for every world, then selected, so the generator
        advances the same whatever the mask (an env calls this every step with the mask of its resets)."""
        off, pitch = self.jitter_offset.clone(), self.jitter_pitch.clone()
        self.resample_jitter()
        self.jitter_offset.copy_(torch.where(mask[:, None], self.jitter_offset, off))
        self.jitter_pitch.copy_(torch.where(mask, self.jitter_pitch, pitch))

    def jitter_state(self) -> dict[str, torch.Tensor]:
        """The per-world jitter and its generator state (for checkpoints)."""
        return {"jitter_offset": self.jitter_offset.clone(), "jitter_pitch": self.jitter_pitch.clone(),
                "generator": self._generator.get_state()}

    def load_jitter_state(self, state: dict[str, torch.Tensor]) -> None:
        """Put back a :meth:`jitter_state`."""
        self.jitter_offset.copy_(state["jitter_offset"])
        self.jitter_pitch.copy_(state["jitter_pitch"])
        self._generator.set_state(state["generator"])

    # -------------------------------------------------------------------------------------- render

    def render(self, body_q) -> torch.Tensor:
        """Render every world from ``body_q`` (a ``newton.State`` or its ``body_q`` array); returns
        ``image`` [N, 2, Ho, Wo]."""
        body_q = getattr(body_q, "body_q", body_q)
        if not isinstance(body_q, wp.array) or body_q.dtype != wp.transform or body_q.shape[0] != self.model.body_count:
            raise TypeError(f"render needs state.body_q (Warp transforms [{self.model.body_count}]), got {type(body_q).__name__}")
        cfg, dev, n = self.cfg, self.model.device, self.num_worlds
        with torch_stream(dev):
            wp.launch(_camera_pose_kernel, dim=n,
                      inputs=[body_q, self._mount, wp.vec3(*cfg.offset), float(cfg.pitch_rad), self._jit_off, self._jit_pitch],
                      outputs=[self.camera_xf], device=dev)
            self._tile_count.zero_()
            wp.launch(_prepare_shapes_kernel, dim=(n, self.max_shapes),
                      inputs=[body_q, self.camera_xf, self._world_shapes, self.model.shape_body, self.model.shape_transform,
                              self.model.shape_type, self.model.shape_scale, self._bound_center, self._bound_radius,
                              self._tile_planes],
                      outputs=[self._rot, self._origin, self._center, self._tile_count, self._tile_vis], device=dev)
            wp.launch(_raycast_kernel, dim=(n, self.num_tiles * cfg.tile_width * cfg.tile_height),
                      inputs=[self._dirs, self._forward, cfg.width, cfg.height, cfg.tile_width, cfg.tile_height,
                              self._tiles_x, self._world_shapes, self.model.shape_type, self.model.shape_scale,
                              self.model.shape_source_ptr, self._shape_cat, self._bound_radius, self._rot, self._origin,
                              self._center, self._tile_count, self._tile_vis, self._obj_type, int(cfg.write_shape_index)],
                      outputs=[self._depth_raw, self._seg_raw, self._shape_raw], device=dev)
        self.reduce()
        return self.image

    def reduce(self) -> torch.Tensor:
        """Post-process and resize ``depth_raw``/``seg_raw`` into ``image`` and ``seg`` (part of render)."""
        with torch_stream(self.model.device):
            self._reducer.launch(self._depth_raw, self._seg_raw, self._image, self._seg)
        return self.image

    def visible_shapes_per_tile(self) -> torch.Tensor:
        """Mean number of shapes tested per tile in the last frame, per world [N] (diagnostics)."""
        return wp.to_torch(self._tile_count).float().mean(dim=1)

    # -------------------------------------------------------------------------------------- Newton's camera

    def newton_camera_transforms(self, out: wp.array | None = None) -> wp.array:
        """This camera's poses in newton.sensors.SensorCamera's convention (looks along -Z, +Y up)."""
        # columns: SensorCamera's X (right) = -y, Y (up) = +z, Z (back) = -x of this camera frame
        fix = wp.quat_from_matrix(wp.mat33(0.0, 0.0, -1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0))
        out = out if out is not None else wp.zeros(self.num_worlds, dtype=wp.transformf, device=self.model.device)
        with torch_stream(self.model.device):
            wp.launch(_newton_transform_kernel, dim=self.num_worlds, inputs=[self.camera_xf, fix], outputs=[out],
                      device=self.model.device)
        return out

    def newton_camera_rays(self) -> wp.array:
        """This camera's pixel rays [H, W, 1, 2] (origin, direction) in SensorCamera's camera space."""
        d = pixel_directions(self.cfg.width, self.cfg.height, self.cfg.hfov_deg)
        ds = np.stack([-d[:, 1], d[:, 2], -d[:, 0]], axis=-1).reshape(self.cfg.height, self.cfg.width, 1, 3)
        rays = np.concatenate([np.zeros_like(ds)[..., None, :], ds[..., None, :]], axis=-2)
        return wp.array(rays.reshape(self.cfg.height, self.cfg.width, 1, 2, 3), dtype=wp.vec3f, device=self.model.device)
