# SPDX-License-Identifier: MIT
"""Object assets: procedural shapes, real meshes, point proxies, surface points, errors."""

import numpy as np
import pytest

from dreamwarp.assets.objects import AssetError, get_object, pad_points


def test_procedural_box_and_chair():
    box = get_object("box")
    assert np.allclose(box.extents, [0.4, 0.3, 0.3])
    assert box.points.shape == (1024, 3)
    # every surface point lies on the box surface: some coordinate at +-half extent
    on_face = np.isclose(np.abs(box.points), [0.2, 0.15, 0.15], atol=1e-6).any(axis=1)
    assert on_face.all()
    assert box.mass == pytest.approx(200 * 0.4 * 0.3 * 0.3, rel=1e-6)
    chair = get_object("chair")
    assert len(chair.primitives) == 6 and len(chair.collision_hulls()) == 6
    lo, hi = chair.mesh.bounds
    assert np.allclose(lo + hi, 0.0, atol=1e-9)  # centred on its bounding box
    assert get_object("box", density=1000.0).mass == pytest.approx(5 * box.mass)


def test_real_objects(assets_dir):
    lb = get_object("largebox", assets_dir)
    assert lb.kind == "mesh" and np.allclose(lb.mesh.vertices.mean(0), 0.0, atol=1e-6)
    assert lb.mass == pytest.approx(7.5, abs=0.3)  # docs/sources.md#data-and-humanoid: hull mass <= 7.5 kg at density 200
    sb = get_object("smallbox", assets_dir)
    assert sb.kind == "points_proxy" and sb.points.shape == (1024, 3)
    raw = np.load(assets_dir / "objects" / "smallbox" / "sample_points.npy")
    assert np.allclose(sb.points[: len(raw)], raw, atol=1e-6)  # padded by repetition
    assert np.allclose(sb.extents, raw.max(0) - raw.min(0), atol=1e-6)


def test_missing_assets_are_clear_errors(tmp_path, monkeypatch):
    monkeypatch.delenv("DREAMWARP_ASSETS", raising=False)
    with pytest.raises(AssetError, match="largebox"):
        get_object("largebox")
    with pytest.raises(AssetError, match="no such object folder"):
        get_object("monitor", tmp_path)
    (tmp_path / "objects" / "broken").mkdir(parents=True)
    (tmp_path / "objects" / "broken" / "sample_points.npy").write_bytes(b"not numpy")
    with pytest.raises(AssetError, match="unreadable point file"):
        get_object("broken", tmp_path)


def test_pad_points_cycles():
    p = np.arange(9, dtype=np.float32).reshape(3, 3)
    out = pad_points(p, 7)
    assert out.shape == (7, 3) and np.array_equal(out[3], p[0]) and np.array_equal(out[6], p[0])
