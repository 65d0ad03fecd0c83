# SPDX-License-Identifier: MIT
"""CoACD wrapper: hulls are convex, cover an L-shaped solid, and a second call is a cache hit (CoACD does not run)."""

from __future__ import annotations

import coacd
import numpy as np
import pytest
import trimesh

from dreamwarp.assets.convex_decomposition import CoacdParams, cache_key, convex_decomposition, default_cache_dir

# L-shaped prism: the square [0, 0.4]^2 minus [0.2, 0.4]^2, 0.1 m thick (volume 0.012 m^3)
_L_XY = [(0.0, 0.0), (0.4, 0.0), (0.4, 0.2), (0.2, 0.2), (0.2, 0.4), (0.0, 0.4)]


def l_prism(h: float = 0.1) -> trimesh.Trimesh:
    n = len(_L_XY)
    verts = [(x, y, 0.0) for x, y in _L_XY] + [(x, y, h) for x, y in _L_XY]
    cap = [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)]  # fan from the reflex corner (0.2, 0.2)
    faces = [(a, c, b) for a, b, c in cap] + [(a + n, b + n, c + n) for a, b, c in cap]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    m = trimesh.Trimesh(np.array(verts), np.array(faces), process=True)
    m.fix_normals()
    return m


def _inside_l(p: np.ndarray) -> np.ndarray:
    x, y, z = p.T
    in_square = (x > 0) & (x < 0.4) & (y > 0) & (y < 0.4) & (z > 0) & (z < 0.1)
    return in_square & ~((x > 0.2) & (y > 0.2))


def _in_hull(h: trimesh.Trimesh, p: np.ndarray, tol: float = 2e-3) -> np.ndarray:
    n = h.face_normals
    d = np.einsum("ij,ij->i", n, h.triangles[:, 0])
    return (p @ n.T - d <= tol).all(axis=1)


@pytest.fixture(scope="module")
def decomposed(tmp_path_factory):
    mesh = l_prism()
    assert mesh.is_watertight and abs(mesh.volume - 0.012) < 1e-9
    cache = tmp_path_factory.mktemp("coacd")
    params = CoacdParams(threshold=0.05, max_convex_hull=4, seed=0)
    hulls = convex_decomposition(mesh, params, cache)
    return mesh, params, cache, hulls


def _count_coacd_runs(monkeypatch, fail: bool = False) -> list[int]:
    """Spy on coacd.run_coacd: the returned list grows by one per call (``fail``: the call raises)."""
    calls: list[int] = []
    real = coacd.run_coacd

    def spy(*args, **kwargs):
        calls.append(1)
        if fail:
            raise AssertionError("CoACD ran although the cache holds the decomposition")
        return real(*args, **kwargs)

    monkeypatch.setattr(coacd, "run_coacd", spy)
    return calls


def test_hulls_are_convex_and_cover_the_solid(decomposed):
    mesh, _, _, hulls = decomposed
    assert 2 <= len(hulls) <= 4  # an L needs at least two convex pieces
    for h in hulls:
        assert h.is_watertight
        assert abs(h.convex_hull.volume - h.volume) < 1e-3 * max(h.volume, 1e-9)  # already convex
    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0, 0], [0.4, 0.4, 0.1], size=(4000, 3))
    inside = pts[_inside_l(pts)]
    covered = np.zeros(len(inside), bool)
    for h in hulls:
        covered |= _in_hull(h, inside)
    assert covered.mean() > 0.97
    # no hull reaches far into the notch of the L (the single convex hull would fill it)
    notch = pts[(pts[:, 0] > 0.26) & (pts[:, 1] > 0.26)]
    assert not any(_in_hull(h, notch).any() for h in hulls)
    total = sum(h.volume for h in hulls)
    assert 0.9 * mesh.volume < total < 1.2 * mesh.volume


def test_second_call_reads_the_cache(decomposed, monkeypatch):
    mesh, params, cache, hulls = decomposed
    files = list(cache.glob("*.npz"))
    assert [f.stem for f in files] == [cache_key(mesh, params)]
    calls = _count_coacd_runs(monkeypatch, fail=True)
    again = convex_decomposition(mesh, params, cache)
    assert calls == []
    assert len(again) == len(hulls)
    for a, b in zip(again, hulls):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)


def test_key_depends_on_mesh_and_parameters():
    mesh = l_prism()
    k = cache_key(mesh, CoacdParams())
    assert k == cache_key(l_prism(), CoacdParams())
    assert k != cache_key(mesh, CoacdParams(threshold=0.1))
    assert k != cache_key(l_prism(0.11), CoacdParams())


def test_corrupt_cache_file_is_recomputed(tmp_path, decomposed, monkeypatch):
    mesh, params, _, hulls = decomposed
    bad = tmp_path / f"{cache_key(mesh, params)}.npz"
    bad.write_bytes(b"not an npz")
    calls = _count_coacd_runs(monkeypatch)
    again = convex_decomposition(mesh, params, tmp_path)
    assert calls == [1] and len(again) == len(hulls)
    convex_decomposition(mesh, params, tmp_path)  # the recomputed result replaced the corrupt file
    assert calls == [1]


def test_bad_input_and_cache_dir(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="cannot decompose"):
        convex_decomposition(trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int)), cache_dir=tmp_path)
    with pytest.raises(ValueError, match="threshold"):
        CoacdParams(threshold=0.0)
    monkeypatch.setenv("DREAMWARP_CACHE", str(tmp_path))
    assert default_cache_dir() == tmp_path / "coacd"
