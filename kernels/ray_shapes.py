# SPDX-License-Identifier: MIT
"""Ray-shape intersections as Warp functions, in the shape's local frame (Newton's conventions:
capsules and cylinders along local z with ``scale = (radius, half_height, .)``, boxes by half
extents, planes at z = 0 with normal +z and ``scale = (width, length)``, 0 = infinite).

Every function returns the ray parameter ``t >= 0`` of the first *front-face* hit, or -1. Rays that
start inside a closed shape, or reach the plane from below, see nothing of it: the behaviour of a
rasteriser with back-face culling (Isaac Gym's camera sensors), which matters because the
DreamMimic camera sits 0.1 m in front of the pelvis centre, inside the pelvis sphere (r = 0.1056).
Newton's own ray functions return the exit hit in that case. ``d`` needs not be unit length for
meshes (t is the parameter along ``o + t d``); the analytic shapes get unit ``d``.
"""

from __future__ import annotations

import warp as wp

GEO_PLANE = wp.constant(1)  # newton.GeoType values
GEO_SPHERE = wp.constant(3)
GEO_CAPSULE = wp.constant(4)
GEO_CYLINDER = wp.constant(6)
GEO_BOX = wp.constant(7)
GEO_MESH = wp.constant(8)
GEO_CONVEX_MESH = wp.constant(10)

SUPPORTED_TYPES = (1, 3, 4, 6, 7, 8, 10)


@wp.func
def ray_sphere(o: wp.vec3, d: wp.vec3, r: float) -> float:
    c = wp.dot(o, o) - r * r
    if c <= 0.0:
        return -1.0  # origin inside
    b = wp.dot(o, d)
    disc = b * b - c
    if disc < 0.0 or b > 0.0:
        return -1.0  # miss, or sphere behind the origin (c > 0 and b > 0)
    return -b - wp.sqrt(disc)


@wp.func
def _cap_entry(o: wp.vec3, d: wp.vec3, zc: float, r: float) -> float:
    """Entering root of the sphere of radius r centred at (0, 0, zc), -1 if none ahead."""
    oc = wp.vec3(o[0], o[1], o[2] - zc)
    b = wp.dot(oc, d)
    c = wp.dot(oc, oc) - r * r
    disc = b * b - c
    if disc < 0.0:
        return -1.0
    t = -b - wp.sqrt(disc)
    return t


@wp.func
def ray_capsule(o: wp.vec3, d: wp.vec3, r: float, h: float) -> float:
    # inside test: distance from o to the segment z in [-h, h] on the axis
    zc = wp.clamp(o[2], -h, h)
    q = wp.vec3(o[0], o[1], o[2] - zc)
    if wp.dot(q, q) <= r * r:
        return -1.0
    best = float(1.0e30)
    # infinite cylinder x^2 + y^2 = r^2, entering root, valid within |z| <= h
    a = d[0] * d[0] + d[1] * d[1]
    if a > 1.0e-12:
        b = o[0] * d[0] + o[1] * d[1]
        c = o[0] * o[0] + o[1] * o[1] - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - wp.sqrt(disc)) / a
            z = o[2] + t * d[2]
            if t >= 0.0 and z >= -h and z <= h:
                best = t
    # end caps: the entering root on the outer half of each sphere
    t = _cap_entry(o, d, h, r)
    if t >= 0.0 and t < best and o[2] + t * d[2] >= h:
        best = t
    t = _cap_entry(o, d, -h, r)
    if t >= 0.0 and t < best and o[2] + t * d[2] <= -h:
        best = t
    if best < 1.0e29:
        return best
    return -1.0


@wp.func
def ray_cylinder(o: wp.vec3, d: wp.vec3, r: float, h: float) -> float:
    if o[0] * o[0] + o[1] * o[1] <= r * r and o[2] >= -h and o[2] <= h:
        return -1.0
    best = float(1.0e30)
    a = d[0] * d[0] + d[1] * d[1]
    if a > 1.0e-12:
        b = o[0] * d[0] + o[1] * d[1]
        c = o[0] * o[0] + o[1] * o[1] - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - wp.sqrt(disc)) / a
            z = o[2] + t * d[2]
            if t >= 0.0 and z >= -h and z <= h:
                best = t
    if wp.abs(d[2]) > 1.0e-12:
        for side in range(2):
            zc = h
            if side == 1:
                zc = -h
            t = (zc - o[2]) / d[2]
            # entering through the disc: moving towards -z at the top, +z at the bottom
            if t >= 0.0 and t < best and (zc - o[2]) * (zc / h) < 0.0:
                x = o[0] + t * d[0]
                y = o[1] + t * d[1]
                if x * x + y * y <= r * r:
                    best = t
    if best < 1.0e29:
        return best
    return -1.0


@wp.func
def ray_box(o: wp.vec3, d: wp.vec3, half: wp.vec3) -> float:
    if wp.abs(o[0]) <= half[0] and wp.abs(o[1]) <= half[1] and wp.abs(o[2]) <= half[2]:
        return -1.0
    t_near = float(-1.0e30)
    t_far = float(1.0e30)
    for i in range(3):
        if wp.abs(d[i]) < 1.0e-12:
            if o[i] < -half[i] or o[i] > half[i]:
                return -1.0
        else:
            inv = 1.0 / d[i]
            t1 = (-half[i] - o[i]) * inv
            t2 = (half[i] - o[i]) * inv
            t_near = wp.max(t_near, wp.min(t1, t2))
            t_far = wp.min(t_far, wp.max(t1, t2))
    if t_near > t_far or t_near < 0.0:
        return -1.0
    return t_near


@wp.func
def ray_plane(o: wp.vec3, d: wp.vec3, size: wp.vec3) -> float:
    if o[2] <= 0.0 or d[2] >= 0.0:
        return -1.0  # below the plane (back face) or moving away from it
    t = -o[2] / d[2]
    if size[0] > 0.0 and wp.abs(o[0] + t * d[0]) > 0.5 * size[0]:
        return -1.0
    if size[1] > 0.0 and wp.abs(o[1] + t * d[1]) > 0.5 * size[1]:
        return -1.0
    return t


@wp.func
def ray_mesh(mesh: wp.uint64, o: wp.vec3, d: wp.vec3, max_t: float) -> float:
    """Closest hit of a wp.Mesh within max_t; a back-face closest hit (origin inside) is a miss."""
    if mesh == wp.uint64(0):
        return -1.0
    q = wp.mesh_query_ray(mesh, o, d, max_t)
    if q.result:
        if wp.dot(d, q.normal) < 0.0:
            return q.t
    return -1.0


@wp.func
def origin_inside(geo: int, o: wp.vec3, scale: wp.vec3) -> bool:
    """Whether the point o (shape frame) lies inside a closed analytic shape (meshes: False)."""
    if geo == GEO_SPHERE:
        return wp.dot(o, o) <= scale[0] * scale[0]
    if geo == GEO_CAPSULE:
        q = wp.vec3(o[0], o[1], o[2] - wp.clamp(o[2], -scale[1], scale[1]))
        return wp.dot(q, q) <= scale[0] * scale[0]
    if geo == GEO_BOX:
        return wp.abs(o[0]) <= scale[0] and wp.abs(o[1]) <= scale[1] and wp.abs(o[2]) <= scale[2]
    if geo == GEO_CYLINDER:
        return o[0] * o[0] + o[1] * o[1] <= scale[0] * scale[0] and wp.abs(o[2]) <= scale[1]
    return False


@wp.func
def ray_shape(geo: int, o: wp.vec3, d: wp.vec3, scale: wp.vec3, mesh: wp.uint64, max_t: float) -> float:
    """Dispatch on the Newton geometry type; (o, d) in the shape frame, d unit length."""
    if geo == GEO_SPHERE:
        return ray_sphere(o, d, scale[0])
    if geo == GEO_CAPSULE:
        return ray_capsule(o, d, scale[0], scale[1])
    if geo == GEO_BOX:
        return ray_box(o, d, scale)
    if geo == GEO_PLANE:
        return ray_plane(o, d, scale)
    if geo == GEO_CYLINDER:
        return ray_cylinder(o, d, scale[0], scale[1])
    if geo == GEO_MESH or geo == GEO_CONVEX_MESH:
        inv = wp.vec3(1.0 / scale[0], 1.0 / scale[1], 1.0 / scale[2])
        return ray_mesh(mesh, wp.cw_mul(o, inv), wp.cw_mul(d, inv), max_t)
    return -1.0
