# SPDX-License-Identifier: MIT
"""Convex decomposition of object meshes with CoACD, cached on disk.

Whole-mesh CoACD of an OMOMO scan takes 30-60 s (docs/simulator.md#usd-scenes; largebox: 16 hulls in 33-53 s), so
results are stored as ``.npz`` under a cache folder (``$DREAMWARP_CACHE/coacd``, default
``~/.cache/dreamwarp/coacd``), keyed by a SHA-256 of the mesh's vertex and face bytes, the
parameters and the coacd version. A second call with the same mesh and parameters only reads the
file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from dreamwarp.assets.npz_cache import cache_root, save_npz_atomic

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CoacdParams:
    """Arguments of ``coacd.run_coacd`` (defaults are coacd's, except where noted)."""

    threshold: float = 0.05  # concavity threshold (coacd default); lower = more, tighter hulls
    max_convex_hull: int = 64  # docs/task.md#objects: Isaac Gym's V-HACD used at most 64 hulls
    max_ch_vertex: int = 64  # docs/task.md#objects: 64 vertices per hull (V-HACD setting)
    preprocess_mode: str = "auto"  # remesh non-manifold input (OMOMO scans are not watertight)
    preprocess_resolution: int = 50
    resolution: int = 2000
    mcts_nodes: int = 20
    mcts_iterations: int = 150
    mcts_max_depth: int = 3
    merge: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.threshold > 0.0:
            raise ValueError(f"coacd threshold must be > 0, got {self.threshold}")
        if self.preprocess_mode not in ("auto", "on", "off"):
            raise ValueError(f"preprocess_mode must be 'auto', 'on' or 'off', got {self.preprocess_mode!r}")


def default_cache_dir() -> Path:
    """``$DREAMWARP_CACHE/coacd`` if set, else ``~/.cache/dreamwarp/coacd``."""
    return cache_root("coacd")


def _coacd_version() -> str:
    try:
        from importlib.metadata import version

        return version("coacd")
    except Exception:  # pragma: no cover - metadata missing in odd installs
        return "unknown"


def cache_key(mesh: trimesh.Trimesh, params: CoacdParams) -> str:
    """Hex SHA-256 of the mesh (float64 vertices, int64 faces), the parameters and coacd's version."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(json.dumps(dataclasses.asdict(params), sort_keys=True).encode())
    h.update(_coacd_version().encode())
    return h.hexdigest()


def _save(path: Path, hulls: list[trimesh.Trimesh]) -> None:
    verts = np.concatenate([h.vertices for h in hulls]).astype(np.float64)
    faces = np.concatenate([h.faces for h in hulls]).astype(np.int64)
    nv = np.array([len(h.vertices) for h in hulls], dtype=np.int64)
    nf = np.array([len(h.faces) for h in hulls], dtype=np.int64)
    save_npz_atomic(path, vertices=verts, faces=faces, vertex_counts=nv, face_counts=nf)


def _load(path: Path) -> list[trimesh.Trimesh]:
    with np.load(path) as z:
        verts, faces, nv, nf = z["vertices"], z["faces"], z["vertex_counts"], z["face_counts"]
    hulls, v0, f0 = [], 0, 0
    for a, b in zip(nv, nf):
        hulls.append(trimesh.Trimesh(verts[v0 : v0 + a], faces[f0 : f0 + b], process=False))
        v0, f0 = v0 + a, f0 + b
    if v0 != len(verts) or f0 != len(faces):
        raise ValueError(f"{path}: inconsistent hull counts")
    return hulls


def convex_decomposition(
    mesh: trimesh.Trimesh, params: CoacdParams | None = None, cache_dir: str | Path | None = None, *, use_cache: bool = True
) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` (same frame), from the cache or a CoACD run that fills it.

    A cache file that cannot be read is logged and recomputed. Raises ValueError for an empty mesh
    and RuntimeError when CoACD returns no hull.
    """
    params = params or CoacdParams()
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise ValueError(f"cannot decompose a mesh with {len(mesh.vertices)} vertices and {len(mesh.faces)} faces")
    path = Path(cache_dir or default_cache_dir()) / f"{cache_key(mesh, params)}.npz"
    if use_cache and path.is_file():
        try:
            return _load(path)
        except Exception as e:  # corrupt or foreign file: recompute
            log.warning("ignoring unreadable coacd cache %s (%s: %s)", path, type(e).__name__, e)
    import coacd

    coacd.set_log_level("error")
    kwargs = dataclasses.asdict(params)
    log.info("coacd: decomposing a mesh of %d faces (threshold %.3g)", len(mesh.faces), params.threshold)
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32)), **kwargs)
    hulls = [trimesh.Trimesh(np.asarray(v, np.float64), np.asarray(f, np.int64), process=False) for v, f in parts]
    hulls = [h for h in hulls if len(h.faces) >= 4]
    if not hulls:
        raise RuntimeError(f"coacd returned no convex hull for a mesh of {len(mesh.faces)} faces")
    if use_cache:
        _save(path, hulls)
    return hulls
