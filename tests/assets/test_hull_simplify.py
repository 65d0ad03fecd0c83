# SPDX-License-Identifier: MIT
"""Simplified collision hulls: inside the exact hull, within their stated error of every exact-hull vertex (checked
with scipy's Qhull and a non-negative least-squares distance to the simplified vertices' hull, nothing of the
module's own geometry), at most K vertices, cached by file bytes and K (a hit runs no simplification), and what
the G1 hands to Newton. The G1 cases run on the mini G1's generated meshes (tests/conftest.py) everywhere and on the
real G1's where ../shared is (the asset is not in git)."""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh
from scipy.optimize import nnls
from scipy.spatial import ConvexHull

from dreamwarp.assets import hull_simplify
from dreamwarp.assets.hull_simplify import (
    HullParams,
    cache_key,
    closest_point_on_triangles,
    simplified_hull,
    simplify_hull,
)

G1_MESHES = "g1/with_hand/meshes"
SMALL = HullParams(max_vertices=20, max_error=1.0)  # for a 5 cm ball of 162 vertices (about 1 cm error)


def distance_to_hull(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Euclidean distance [N] of each point to conv(vertices): min |sum_i l_i (v_i - x)| over l >= 0, sum l = 1,
    by NNLS with the sum as an extra row of weight w (about the point: the penalty's relative error is ~ d^2 / w^2),
    then l rescaled to sum 1 (a point of the hull, so never below the true distance)."""
    w = 1.0e4
    out = np.empty(len(points))
    for k, x in enumerate(points):
        a = np.vstack([(vertices - x).T, w * np.ones(len(vertices))])
        lam, _ = nnls(a, np.array([0.0, 0.0, 0.0, w]))
        out[k] = np.linalg.norm((vertices - x).T @ (lam / lam.sum()))
    return out


def _exact_hull_vertices(mesh_file) -> np.ndarray:
    v = np.asarray(trimesh.load(mesh_file, force="mesh").vertices, dtype=np.float64)
    return v[ConvexHull(v).vertices]


@pytest.mark.parametrize(("robot", "mesh"), [("mini-g1", "foot"), ("mini-g1", "hand"),
                                           *(("g1", link) for link in ("left_hip_roll_link", "left_hand_thumb_2_link",
                                                                       "left_ankle_roll_link", "left_hand_thumb_0_link"))])
def test_g1_hull_is_inside_the_exact_hull_and_within_its_error(robot, mesh, request):
    root = request.getfixturevalue("mini_g1_assets" if robot == "mini-g1" else "assets_dir")
    f = root / G1_MESHES / f"{mesh}.STL"
    params = HullParams()
    h = simplify_hull(trimesh.load(f, force="mesh").vertices, params, source=str(f))
    exact = _exact_hull_vertices(f)
    assert h.source_vertices == len(exact)
    assert 4 <= len(h.vertices) <= params.max_vertices
    # every simplified vertex is an extreme point of its own hull and lies inside the exact hull (a subset of its vertices)
    assert len(ConvexHull(h.vertices).vertices) == len(h.vertices)
    eq = ConvexHull(exact).equations
    assert (h.vertices @ eq[:, :3].T + eq[:, 3]).max() < 1e-9
    # the stated error is the one-sided Hausdorff distance: the farthest exact-hull vertex from the simplified hull
    d = distance_to_hull(exact, h.vertices)
    assert d.max() == pytest.approx(h.error, abs=2e-7)
    assert h.error <= params.max_error
    # an honest closed convex mesh: watertight, outward faces, its volume scipy's
    m = h.mesh()
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert m.volume == pytest.approx(ConvexHull(h.vertices).volume, rel=1e-9)


def test_more_vertices_give_a_smaller_error_on_a_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.1)  # 642 vertices
    errors = [simplify_hull(sphere.vertices, HullParams(max_vertices=k, max_error=1.0)).error for k in (16, 64, 256)]
    assert errors[0] > errors[1] > errors[2] > 0
    assert errors[0] < 0.1  # inside the sphere: never more than its radius


def test_closest_point_on_triangles_is_the_nnls_nearest_point():
    rng = np.random.default_rng(0)
    tri, p = rng.normal(size=(300, 3, 3)), 2.0 * rng.normal(size=(300, 3))
    tri[:20, 2] = tri[:20, 0] + 1e-3 * (tri[:20, 1] - tri[:20, 0]) + 1e-4 * rng.normal(size=(20, 3))  # sliver triangles
    c = closest_point_on_triangles(tri, p)
    own = np.linalg.norm(c - p, axis=1)
    ref = np.array([distance_to_hull(p[k : k + 1], tri[k])[0] for k in range(len(tri))])
    assert np.allclose(own, ref, rtol=1e-4, atol=1e-9)
    for k in range(len(tri)):  # the point is on its triangle: barycentric coordinates in [0, 1]
        w = np.linalg.lstsq(np.column_stack([tri[k, 1] - tri[k, 0], tri[k, 2] - tri[k, 0]]), c[k] - tri[k, 0], rcond=None)[0]
        assert w.min() >= -1e-6 and w.sum() <= 1 + 1e-6


def _stl(path, subdivisions: int = 2, radius: float = 0.05):
    trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius).export(path)
    return path


def test_a_cache_hit_runs_no_simplification(tmp_path, monkeypatch):
    f = _stl(tmp_path / "ball.stl")
    cache = tmp_path / "cache"
    calls = []
    real = hull_simplify.simplify_hull
    monkeypatch.setattr(hull_simplify, "simplify_hull", lambda *a, **k: calls.append(1) or real(*a, **k))
    first = simplified_hull(f, SMALL, cache)
    assert calls == [1] and len(list(cache.glob("*.npz"))) == 1

    def banned(*_a, **_k):
        raise AssertionError("a cache hit must not read the mesh or simplify it")

    monkeypatch.setattr(hull_simplify, "simplify_hull", banned)
    monkeypatch.setattr(hull_simplify.trimesh, "load", banned)
    again = simplified_hull(f, SMALL, cache)
    assert np.array_equal(again.vertices, first.vertices) and np.array_equal(again.faces, first.faces)
    assert again.error == first.error and again.source_vertices == first.source_vertices
    # another K or other mesh bytes miss the cache
    with pytest.raises(AssertionError, match="cache hit must not"):
        simplified_hull(f, HullParams(max_vertices=21, max_error=1.0), cache)
    _stl(f, radius=0.06)
    with pytest.raises(AssertionError, match="cache hit must not"):
        simplified_hull(f, SMALL, cache)


def test_the_key_is_the_bytes_and_the_params():
    k = cache_key(b"abc", HullParams())
    assert k == cache_key(b"abc", HullParams())
    assert k != cache_key(b"abd", HullParams()) and k != cache_key(b"abc", HullParams(max_vertices=65))
    assert k != cache_key(b"abc", HullParams(max_error=4e-3))


def test_an_unreadable_cache_file_is_recomputed(tmp_path, caplog):
    f = _stl(tmp_path / "ball.stl")
    cache = tmp_path / "cache"
    first = simplified_hull(f, SMALL, cache)
    (path,) = cache.glob("*.npz")
    path.write_bytes(b"not a zip")
    with caplog.at_level(logging.WARNING, logger="dreamwarp.assets.hull_simplify"):
        again = simplified_hull(f, SMALL, cache)
    assert "ignoring unreadable hull cache" in caplog.text
    assert np.array_equal(again.vertices, first.vertices)


@pytest.mark.filterwarnings("ignore:invalid value encountered in divide")  # trimesh on the flat mesh
def test_bad_input_is_named(tmp_path):
    with pytest.raises(ValueError, match="max_vertices must be >= 4"):
        HullParams(max_vertices=3)
    flat = trimesh.Trimesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]), np.array([[0, 1, 2], [1, 3, 2]]))
    flat.export(tmp_path / "flat.stl")
    with pytest.raises(ValueError, match="flat.stl: the points are flat"):
        simplified_hull(tmp_path / "flat.stl", cache_dir=tmp_path / "cache")
    f = _stl(tmp_path / "ball.stl")
    with pytest.raises(ValueError, match=r"ball.stl: the convex hull of 162 vertices simplified to 8 leaves a vertex"):
        simplified_hull(f, HullParams(max_vertices=8, max_error=1e-3), cache_dir=tmp_path / "cache")


def test_the_g1_reaches_newton_with_bounded_certified_hulls(g1_assets):
    """Every G1 mesh collision shape is a CONVEX_MESH of <= 64 vertices (so Newton's finalize builds no support
    table, which it does from 256) and passes Newton's own hull check (its exact hulls: 4 of 40 did not)."""
    import newton

    from dreamwarp.assets.robots import get_robot
    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.urdf_world import add_urdf_robot

    try:
        from newton._src.sim.builder import _convex_hull_adjacency
    except ImportError:  # pragma: no cover - Newton moved its private hull check
        _convex_hull_adjacency = None
    b = newton.ModelBuilder()
    robot = get_robot("g1", g1_assets)
    add_urdf_robot(b, robot, SimConfig())
    hulls = [s for s in range(b.shape_count) if b.shape_type[s] == newton.GeoType.CONVEX_MESH]
    meshes = ET.parse(robot.urdf).getroot().findall("link/collision/geometry/mesh")
    assert len(hulls) == len(meshes) > 0  # one hull per mesh collision of the file (the real G1: 40, the mini: 4)
    for s in hulls:
        mesh = b.shape_source[s]
        assert 4 <= len(mesh.vertices) <= HullParams().max_vertices, b.shape_label[s]
        if _convex_hull_adjacency is not None:
            assert _convex_hull_adjacency(mesh) is not None, b.shape_label[s]
