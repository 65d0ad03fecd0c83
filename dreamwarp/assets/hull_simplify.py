# SPDX-License-Identifier: MIT
"""Convex hulls of collision meshes with a bounded vertex count, cached on disk.

Newton's ``ModelBuilder.finalize`` checks every ``CONVEX_MESH`` collision shape's topology with Python loops over
its faces and vertices (``_convex_hull_adjacency``) and builds a support lookup table for hulls of >= 256
vertices: the G1's 40 exact hulls (46,231 vertices, 89,218 faces) took 27 of a 47 s env build on the 2-core VM
(BENCHMARKS.md, G1 section). Yet the MuJoCo solver never simulated those hulls: Newton hands MuJoCo each mesh with
``Mesh.maxhullvert`` = 64, and MuJoCo's collision hull of it has at most 64 vertices (the exact foot's: 124 faces).
Here each mesh's convex hull is reduced once by Qhull with that cap (scipy, ``Qt TA{max_vertices - 4}``, as Newton's
``remesh_convex_hull``), so Newton and MuJoCo see one 64-vertex hull and MuJoCo's contacts stay as they were: the standing G1 keeps its root at 0.783 m. The result is the hull of
a subset of the exact hull's vertices, so it lies inside the exact hull: the one-sided error (how far an exact-hull
vertex lies outside it, Euclidean, nearest facet point) is the Hausdorff distance between the two; on the G1 it is
0.15-12.9 mm (feet 9.0 mm), and a hull whose error exceeds ``max_error`` is refused with an error naming the file.
A greedy farthest-point choice of 64 vertices was tried first: errors <= 4.1 mm, but the standing G1 rocked and
tipped over within 60 steps (its soles' contact patches in MuJoCo's plane-convex test changed), so it was dropped.

Results are stored as ``.npz`` under ``$DREAMWARP_CACHE/hulls`` (default ``~/.cache/dreamwarp/hulls``, beside
:mod:`dreamwarp.assets.convex_decomposition`'s ``coacd`` folder), keyed by a SHA-256 of the mesh file's bytes, the
parameters and :data:`ALGORITHM_VERSION`; a cache hit reads neither the mesh nor recomputes the hull.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from dreamwarp.assets.npz_cache import cache_root, save_npz_atomic

log = logging.getLogger(__name__)

ALGORITHM_VERSION = "qhull-Qt-TA-v3"  # part of the cache key: bump when simplify_hull's output changes


@dataclass(frozen=True)
class HullParams:
    """Vertex budget and error bound of :func:`simplify_hull` (lengths in the mesh's unit, m for the G1).

    max_vertices 64: Newton's ``Mesh.maxhullvert`` default, the cap MuJoCo already put on every exact hull it was
    given, so MuJoCo's contacts stay; below Newton's 256-vertex support lookup table. The G1's 40 links are then
    0.15-12.9 mm off their exact hulls (BENCHMARKS.md, G1 section).
    """

    max_vertices: int = 64
    max_error: float = 15.0e-3  # refuse a hull that leaves a source vertex farther out (measured: 12.9 mm, logo_link)

    def __post_init__(self) -> None:
        if self.max_vertices < 4:
            raise ValueError(f"HullParams.max_vertices must be >= 4 (a tetrahedron), got {self.max_vertices}")
        if not self.max_error > 0.0:
            raise ValueError(f"HullParams: max_error must be > 0, got {self.max_error}")


@dataclass(frozen=True)
class SimplifiedHull:
    """vertices [V, 3] (a subset of the exact hull's), faces [F, 3] (outward winding), error: max Euclidean distance
    of an exact-hull vertex outside this hull, source_vertices: the exact hull's vertex count."""

    vertices: np.ndarray
    faces: np.ndarray
    error: float
    source_vertices: int

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def default_cache_dir() -> Path:
    """``$DREAMWARP_CACHE/hulls`` if set, else ``~/.cache/dreamwarp/hulls``."""
    return cache_root("hulls")


def cache_key(source: bytes, params: HullParams) -> str:
    """Hex SHA-256 of the mesh file's bytes, the parameters and the algorithm version."""
    h = hashlib.sha256()
    h.update(source)
    h.update(json.dumps(dataclasses.asdict(params), sort_keys=True).encode())
    h.update(ALGORITHM_VERSION.encode())
    return h.hexdigest()


def _spanning_tetrahedron(points: np.ndarray) -> list[int]:
    """Indices of four points spanning the set: farthest from the centroid, farthest from that, from their line,
    from their plane. ValueError for a flat set."""
    i0 = int(np.argmax(((points - points.mean(axis=0)) ** 2).sum(axis=1)))
    i1 = int(np.argmax(((points - points[i0]) ** 2).sum(axis=1)))
    r, d = points - points[i0], points[i1] - points[i0]
    i2 = int(np.argmax(np.linalg.norm(np.cross(r, d), axis=1)))
    n = np.cross(d, points[i2] - points[i0])
    i3 = int(np.argmax(np.abs(r @ n)))
    scale = float(np.ptp(points, axis=0).max())
    if abs(float(r[i3] @ n)) <= 1e-9 * scale**3:
        raise ValueError(f"the points are flat (extent {scale:.3g}): no 3D hull")
    return [i0, i1, i2, i3]


def closest_point_on_triangles(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The point [N, 3] of each triangle tri [N, 3, 3] nearest to p [N, 3] (Ericson, Real-Time Collision Detection
    5.1.5: Voronoi regions of the vertices, edges and face; trimesh.triangles.closest_point was off by 4e-5 m on a
    G1 finger hull's thin facets)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    dot = lambda u, v: np.einsum("ni,ni->n", u, v)
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = p - b, p - c
    d3, d4, d5, d6 = dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        out = a + ab * v[:, None] + ac * w[:, None]  # the face region
        t_ab, t_ac = d1 / (d1 - d3), d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    rules = (  # (region, nearest point) in Ericson's order: the first region that holds wins
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[:, None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[:, None]),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + (c - b) * t_bc[:, None]),
    )
    done = np.zeros(len(p), dtype=bool)
    for mask, q in rules:
        m = mask & ~done
        out[m] = q[m]
        done |= m
    return out


def outside_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Euclidean distance [N] of each point [N, 3] outside the closed convex mesh (vertices [V, 3], faces [F, 3]);
    0 inside. The nearest point of a convex polytope to an outside point lies on a facet whose plane the point is
    in front of, so only those (point, facet) pairs are measured (point-triangle distance); "in front" allows a
    rounding margin, so the facet a point lies on (plane distance ~0) is never left out."""
    tri = vertices[faces]  # [F, 3, 3]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    tri, n = tri[area2 > 0], n[area2 > 0] / area2[area2 > 0, None]  # a zero-area facet bounds nothing
    n *= np.sign(np.einsum("fi,fi->f", n, tri[:, 0] - vertices.mean(axis=0)))[:, None]  # outward
    plane = points @ n.T - np.einsum("fi,fi->f", n, tri[:, 0])  # [N, F] signed distances
    outside = plane.max(axis=1) > 0.0
    eps = 1e-9 * max(float(np.ptp(vertices, axis=0).max()), 1e-12)
    pi, fi = np.nonzero((plane > -eps) & outside[:, None])
    out = np.full(len(points), np.inf)
    out[~outside] = 0.0
    d = np.linalg.norm(closest_point_on_triangles(tri[fi], points[pi]) - points[pi], axis=1)
    np.minimum.at(out, pi, d)
    return out


def simplify_hull(points: np.ndarray, params: HullParams = HullParams(), source: str = "points") -> SimplifiedHull:
    """The convex hull of ``points`` [N, 3] reduced to at most ``params.max_vertices`` of its vertices (see the
    module docstring). ValueError naming ``source`` for a flat set or an error above ``params.max_error``."""
    from scipy.spatial import ConvexHull

    exact = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    pts = np.asarray(exact.vertices, dtype=np.float64)
    try:
        _spanning_tetrahedron(pts)
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None
    sel = ConvexHull(pts, qhull_options=f"Qt TA{params.max_vertices - 4}").vertices  # TA: points added after the simplex
    hull = trimesh.convex.convex_hull(pts[sel])
    verts, faces = np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int64)
    error = float(outside_distance(pts, verts, faces).max())
    if error > params.max_error:
        raise ValueError(f"{source}: the convex hull of {len(pts)} vertices simplified to {len(verts)} leaves a vertex "
                         f"{error:.4g} outside (max_error {params.max_error:.4g}): raise HullParams.max_vertices")
    return SimplifiedHull(verts, faces, error, len(pts))


def _save(path: Path, hull: SimplifiedHull) -> None:
    save_npz_atomic(path, vertices=hull.vertices, faces=hull.faces, error=hull.error, source_vertices=hull.source_vertices)


def _load(path: Path) -> SimplifiedHull:
    with np.load(path) as z:
        hull = SimplifiedHull(z["vertices"], z["faces"], float(z["error"]), int(z["source_vertices"]))
    if hull.vertices.ndim != 2 or hull.vertices.shape[1] != 3 or hull.faces.ndim != 2 or hull.faces.shape[1] != 3 \
            or len(hull.faces) < 4 or hull.faces.min() < 0 or hull.faces.max() >= len(hull.vertices):
        raise ValueError(f"{path}: not a hull (vertices {hull.vertices.shape}, faces {hull.faces.shape})")
    return hull


def simplified_hull(mesh_file: str | Path, params: HullParams = HullParams(), cache_dir: str | Path | None = None,
                    *, use_cache: bool = True) -> SimplifiedHull:
    """The simplified convex hull of the mesh file (any format trimesh reads), from the cache or computed and stored.
    A cache file that cannot be read is logged and recomputed."""
    mesh_file = Path(mesh_file)
    data = mesh_file.read_bytes()
    path = Path(cache_dir or default_cache_dir()) / f"{cache_key(data, params)}.npz"
    if use_cache and path.is_file():
        try:
            return _load(path)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:  # corrupt or foreign file: recompute
            log.warning("ignoring unreadable hull cache %s (%s: %s)", path, type(e).__name__, e)
    mesh = trimesh.load(mesh_file, force="mesh")
    hull = simplify_hull(np.asarray(mesh.vertices), params, source=str(mesh_file))
    log.info("%s: convex hull of %d vertices -> %d, error %.2f mm", mesh_file.name, hull.source_vertices,
             len(hull.vertices), 1e3 * hull.error)
    if use_cache:
        _save(path, hull)
    return hull
