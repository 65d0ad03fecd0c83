# SPDX-License-Identifier: MIT
"""Ray-shape intersections against Newton's own ray functions (an independent implementation) for
rays from outside each shape, and front-face-only behaviour for rays from inside."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from newton._src.geometry import raycast

from dreamwarp.kernels.ray_shapes import GEO_BOX, GEO_CAPSULE, GEO_CYLINDER, GEO_PLANE, GEO_SPHERE, origin_inside, ray_shape


@wp.kernel
def _both(geo: int, o: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), scale: wp.vec3,
          ours: wp.array(dtype=float), theirs: wp.array(dtype=float), inside: wp.array(dtype=int)):
    i = wp.tid()
    ours[i] = ray_shape(geo, o[i], d[i], scale, wp.uint64(0), 1.0e30)
    t = float(-1.0)
    if geo == GEO_SPHERE:
        t, _n = raycast.ray_intersect_sphere(o[i], d[i], scale[0])
    elif geo == GEO_CAPSULE:
        t, _n = raycast.ray_intersect_capsule(o[i], d[i], scale[0], scale[1])
    elif geo == GEO_BOX:
        t, _n = raycast.ray_intersect_box(o[i], d[i], scale)
    elif geo == GEO_CYLINDER:
        t, _n = raycast.ray_intersect_cylinder(o[i], d[i], scale[0], scale[1], 0.0)
    elif geo == GEO_PLANE:
        t, _n = raycast.ray_intersect_plane(o[i], d[i], scale, True)
    theirs[i] = t
    inside[i] = int(origin_inside(geo, o[i], scale))


@pytest.mark.parametrize("geo, scale", [(3, (0.3, 0, 0)), (4, (0.1, 0.25, 0)), (7, (0.2, 0.1, 0.3)), (6, (0.15, 0.2, 0)),
                                        (1, (0.0, 0.0, 0.0)), (1, (1.0, 0.5, 0.0))])
def test_entry_hits_match_newton_and_inside_sees_nothing(geo, scale):
    rng = np.random.default_rng(geo)
    m = 4000
    o = rng.uniform(-0.6, 0.6, (m, 3)).astype(np.float32)
    # aim most rays at points near the shape so that about half hit
    target = rng.uniform(-0.3, 0.3, (m, 3))
    d = target - o + 0.05 * rng.normal(size=(m, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    arrs = [wp.array(o, dtype=wp.vec3), wp.array(d, dtype=wp.vec3)]
    ours, theirs, inside = wp.zeros(m, dtype=float), wp.zeros(m, dtype=float), wp.zeros(m, dtype=int)
    wp.launch(_both, dim=m, inputs=[geo, *arrs, wp.vec3(*scale)], outputs=[ours, theirs, inside])
    ours, theirs, inside = ours.numpy(), theirs.numpy(), inside.numpy().astype(bool)
    if geo == 1:
        inside = o[:, 2] <= 0.0  # the plane's back side
    else:
        assert 20 <= inside.sum() <= 0.6 * m  # both cases are exercised
    assert (ours[inside] == -1.0).all()  # from inside (or behind the plane): nothing
    out = ~inside
    hit = theirs[out] >= 0
    assert 0.2 < hit.mean() < 0.95
    np.testing.assert_allclose(ours[out][hit], theirs[out][hit], rtol=1e-4, atol=1e-5)
    assert (ours[out][~hit] == -1.0).all()
