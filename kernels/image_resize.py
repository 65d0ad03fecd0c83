# SPDX-License-Identifier: MIT
"""DreamMimic's depth post-processing and the 80 x 60 -> 32 x 32 resize, on the device.

Depth (docs/task.md#image) on the view-axis distance z: ``0 if z < near else min(z, far) / far``
(Gym's "clamp below at -2, values > -0.15 -> 0, negate, divide by 2" on its negative depth).

Resize: torchvision ``Resize`` on a tensor is ``F.interpolate(mode="bilinear",
align_corners=False, antialias=True)``: per axis a triangle filter stretched by the scale
(in/out), weights normalised per output pixel. :func:`aa_bilinear_taps` rebuilds ATen's taps
(``_compute_weights_aa``), so the kernel gives torch's numbers. Applied to the processed depth
and to the object mask ``seg >= 2``; the segmentation ids are sampled nearest-exact.
"""

from __future__ import annotations

import numpy as np
import warp as wp

SEG_OBJECT = wp.constant(2)  # docs/task.md#image: object segments are 2 + object-type index


def aa_bilinear_taps(in_size: int, out_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Antialiased bilinear taps along one axis: (start [out], count [out], weights [out, max]);
    output i is ``sum_j weights[i, j] * x[start[i] + j]``."""
    scale = in_size / out_size
    support = scale if scale >= 1.0 else 1.0  # bilinear: interp_size 2 -> support = 1 * scale
    invscale = 1.0 / scale if scale >= 1.0 else 1.0
    starts, counts, weights = [], [], []
    for i in range(out_size):
        center = scale * (i + 0.5)
        xmin = max(int(center - support + 0.5), 0)
        xsize = min(int(center + support + 0.5), in_size) - xmin
        w = np.array([max(0.0, 1.0 - abs((j + xmin - center + 0.5) * invscale)) for j in range(xsize)])
        if w.sum() > 0:
            w = w / w.sum()
        starts.append(xmin)
        counts.append(xsize)
        weights.append(w)
    table = np.zeros((out_size, max(counts)), np.float32)
    for i, w in enumerate(weights):
        table[i, : len(w)] = w
    return np.asarray(starts, np.int32), np.asarray(counts, np.int32), table


def nearest_exact_index(in_size: int, out_size: int) -> np.ndarray:
    """Source index per output index for ``mode="nearest-exact"``: floor((i + 0.5) * in / out)."""
    return np.minimum(np.floor((np.arange(out_size) + 0.5) * in_size / out_size), in_size - 1).astype(np.int32)


@wp.func
def processed_depth(z: float, near: float, far: float) -> float:
    if z < near:
        return 0.0
    return wp.min(z, far) / far


@wp.kernel
def _reduce_kernel(
    depth_raw: wp.array3d(dtype=float),
    seg_raw: wp.array3d(dtype=wp.int32),
    y_start: wp.array(dtype=wp.int32),
    y_count: wp.array(dtype=wp.int32),
    y_w: wp.array2d(dtype=float),
    x_start: wp.array(dtype=wp.int32),
    x_count: wp.array(dtype=wp.int32),
    x_w: wp.array2d(dtype=float),
    y_near: wp.array(dtype=wp.int32),
    x_near: wp.array(dtype=wp.int32),
    near: float,
    far: float,
    image: wp.array4d(dtype=float),  # out [N, 2, Ho, Wo]: processed depth, object mask
    seg: wp.array3d(dtype=wp.int32),  # out [N, Ho, Wo]
):
    w, oy, ox = wp.tid()
    acc_d = float(0.0)
    acc_m = float(0.0)
    y0 = y_start[oy]
    x0 = x_start[ox]
    for i in range(y_count[oy]):
        row_d = float(0.0)
        row_m = float(0.0)
        for j in range(x_count[ox]):
            wx = x_w[ox, j]
            row_d += wx * processed_depth(depth_raw[w, y0 + i, x0 + j], near, far)
            if seg_raw[w, y0 + i, x0 + j] >= SEG_OBJECT:
                row_m += wx
        acc_d += y_w[oy, i] * row_d
        acc_m += y_w[oy, i] * row_m
    image[w, 0, oy, ox] = acc_d
    image[w, 1, oy, ox] = acc_m
    seg[w, oy, ox] = seg_raw[w, y_near[oy], x_near[ox]]


class ImageReducer:
    """Device tables of one (H, W) -> (Ho, Wo) resize; :meth:`launch` fills ``image`` and ``seg``."""

    def __init__(self, height: int, width: int, out_height: int, out_width: int, near: float, far: float, device) -> None:
        ys, yc, yw = aa_bilinear_taps(height, out_height)
        xs, xc, xw = aa_bilinear_taps(width, out_width)
        self.out_shape = (out_height, out_width)
        self.near, self.far, self.device = float(near), float(far), device
        self._taps = [
            wp.array(ys, device=device), wp.array(yc, device=device), wp.array(yw, dtype=float, device=device),
            wp.array(xs, device=device), wp.array(xc, device=device), wp.array(xw, dtype=float, device=device),
            wp.array(nearest_exact_index(height, out_height), device=device),
            wp.array(nearest_exact_index(width, out_width), device=device),
        ]

    def launch(self, depth_raw: wp.array, seg_raw: wp.array, image: wp.array, seg: wp.array) -> None:
        wp.launch(_reduce_kernel, dim=(depth_raw.shape[0], *self.out_shape),
                  inputs=[depth_raw, seg_raw, *self._taps, self.near, self.far], outputs=[image, seg], device=self.device)
