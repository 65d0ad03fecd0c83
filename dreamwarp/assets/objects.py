# SPDX-License-Identifier: MIT
"""Objects the humanoid interacts with: meshes, proxies, procedural primitives, surface points.

Real OMOMO objects (docs/task.md#objects) come from an assets folder laid out as
``<assets>/objects/<name>/{<name>.obj, sample_points.npy}``; meshes are Y-up and centred at their
vertex mean, the frame the clip's object pose refers to. smallbox and suitcase have no mesh: their
proxy is the convex hull of ``sample_points.npy``. The procedural objects of the embedded default
data ("box", "chair") are unions of boxes defined here, z-up, centred at their bounding-box centre.

The point cloud used by the interaction graph, the object reward and the metrics is 1024 surface
points (InterMimic, docs/task.md#objects: ``sample_surface_even(mesh, 1024, seed=2024)``, padded by repetition).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

NUM_SURFACE_POINTS = 1024  # docs/task.md#objects: InterMimic samples 1024 points
SURFACE_SEED = 2024  # InterMimic sample_surface_even(..., seed=2024), docs/task.md#objects
DEFAULT_DENSITY = 200.0  # docs/task.md#objects: InterMimic objectDensity 200 in omomo_train
REAL_OBJECTS = ("largebox", "largetable", "plasticbox", "smallbox", "suitcase", "woodchair")


class AssetError(FileNotFoundError):
    """An object that cannot be built (unknown name, missing or unreadable files)."""


@dataclass(frozen=True)
class BoxPrimitive:
    """A box in the object frame: centre (m), orientation (xyzw), half extents (m)."""

    center: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    half_extents: tuple[float, float, float]

    def mesh(self) -> trimesh.Trimesh:
        x, y, z, w = self.quat_xyzw
        t = trimesh.transformations.quaternion_matrix([w, x, y, z])
        t[:3, 3] = self.center
        return trimesh.creation.box(extents=2.0 * np.asarray(self.half_extents), transform=t)


@dataclass
class ObjectAsset:
    """One object type.

    mesh: visual mesh or proxy in the object frame. points: [1024, 3] surface points, object frame.
    primitives: boxes for procedural objects (collide as boxes), else None. density: kg/m^3.
    kind: "mesh" (real scan), "points_proxy" (hull of sample points) or "procedural".
    """

    name: str
    mesh: trimesh.Trimesh
    points: np.ndarray
    primitives: list[BoxPrimitive] | None = None
    density: float = DEFAULT_DENSITY
    kind: str = "mesh"
    source: str = ""
    _hull: trimesh.Trimesh | None = field(default=None, repr=False)

    def collision_hulls(self) -> list[trimesh.Trimesh]:
        """Convex pieces for collision: the boxes of a procedural object, else one convex hull.

        Finer convex decompositions (coacd) are built by the scene module and cached on disk.
        """
        if self.primitives is not None:
            return [p.mesh() for p in self.primitives]
        if self._hull is None:
            self._hull = self.mesh.convex_hull
        return [self._hull]

    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned bounding-box size in the object frame, (3,) m."""
        return self.mesh.extents

    def volume(self) -> float:
        """Volume (m^3) of the collision pieces; scans are not watertight, so hulls are used."""
        return float(sum(h.volume for h in self.collision_hulls()))

    @property
    def mass(self) -> float:
        return self.density * self.volume()


def _identity() -> tuple[float, float, float, float]:
    return (0.0, 0.0, 0.0, 1.0)


def _procedural_box() -> list[BoxPrimitive]:
    """A 0.4 x 0.3 x 0.3 m box (carried and pushed in the default clips)."""
    return [BoxPrimitive((0.0, 0.0, 0.0), _identity(), (0.2, 0.15, 0.15))]


CHAIR_SEAT_HEIGHT = 0.45  # m, top of the seat above the floor
CHAIR_SIZE = 0.44  # m, seat width and depth


def _procedural_chair() -> list[BoxPrimitive]:
    """A chair of boxes: 4 legs, a seat, a backrest (at -x). Frame centred on its bounding box."""
    s, h, leg, seat_t, back_h, back_t = CHAIR_SIZE, CHAIR_SEAT_HEIGHT, 0.03, 0.04, 0.42, 0.04
    total_h = h + back_h
    zc = total_h / 2.0  # frame origin at the bounding-box centre
    parts = [BoxPrimitive((0.0, 0.0, h - seat_t / 2 - zc), _identity(), (s / 2, s / 2, seat_t / 2))]
    leg_h = h - seat_t
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(BoxPrimitive((sx * (s / 2 - leg), sy * (s / 2 - leg), leg_h / 2 - zc), _identity(), (leg, leg, leg_h / 2)))
    parts.append(BoxPrimitive((-s / 2 + back_t / 2, 0.0, h + back_h / 2 - zc), _identity(), (back_t / 2, s / 2, back_h / 2)))
    return parts


PROCEDURAL_OBJECTS = {"box": _procedural_box, "chair": _procedural_chair}


def surface_points(mesh: trimesh.Trimesh, count: int = NUM_SURFACE_POINTS, seed: int = SURFACE_SEED) -> np.ndarray:
    """[count, 3] evenly spread surface points, padded by repetition (as InterMimic does)."""
    pts, _ = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    if len(pts) == 0:
        raise AssetError(f"could not sample surface points from a mesh with {len(mesh.faces)} faces")
    return pad_points(np.asarray(pts, dtype=np.float32), count)


def pad_points(pts: np.ndarray, count: int = NUM_SURFACE_POINTS) -> np.ndarray:
    """Repeat points cyclically to exactly ``count`` rows, [P, 3] -> [count, 3]."""
    reps = -(-count // len(pts))
    return np.tile(pts, (reps, 1))[:count].astype(np.float32)


def resolve_assets_dir(assets_dir: str | Path | None = None, near: str | Path | None = None) -> Path | None:
    """Where the real object assets are: the argument, $DREAMWARP_ASSETS, or an ``assets`` folder
    found walking up from ``near`` (e.g. a data folder inside a checkout of the shared layout)."""
    if assets_dir is not None:
        return Path(assets_dir)
    env = os.environ.get("DREAMWARP_ASSETS")
    if env:
        return Path(env)
    if near is not None:
        p = Path(near).resolve()
        for parent in [p, *p.parents][:4]:
            cand = parent / "assets" / "objects"
            if cand.is_dir():
                return cand.parent
    return None


def get_object(name: str, assets_dir: str | Path | None = None, *, density: float | None = None) -> ObjectAsset:
    """The object called ``name``: procedural ("box", "chair") or a real one from ``assets_dir``."""
    if name in PROCEDURAL_OBJECTS:
        return _procedural(name, density)
    root = resolve_assets_dir(assets_dir)
    if root is None:
        raise AssetError(
            f"object {name!r} needs its mesh or sample points: pass an assets folder (--assets DIR holding "
            f"objects/{name}/) or set DREAMWARP_ASSETS; procedural objects are {sorted(PROCEDURAL_OBJECTS)}"
        )
    return _load_real(name, str(Path(root).resolve()), density)


@functools.lru_cache(maxsize=None)
def _procedural_cached(name: str) -> ObjectAsset:
    parts = PROCEDURAL_OBJECTS[name]()
    mesh = trimesh.util.concatenate([p.mesh() for p in parts])
    return ObjectAsset(name, mesh, surface_points(mesh), parts, DEFAULT_DENSITY, "procedural", "dreamwarp.assets.objects")


def _procedural(name: str, density: float | None) -> ObjectAsset:
    a = _procedural_cached(name)
    return ObjectAsset(a.name, a.mesh, a.points, a.primitives, density or a.density, a.kind, a.source)


@functools.lru_cache(maxsize=None)
def _load_real_cached(name: str, root: str) -> ObjectAsset:
    folder = Path(root) / "objects" / name
    if not folder.is_dir():
        raise AssetError(f"{folder}: no such object folder (object {name!r})")
    obj = folder / f"{name}.obj"
    npy = folder / "sample_points.npy"
    if obj.is_file():
        try:
            mesh = trimesh.load(str(obj), force="mesh", process=False)
        except Exception as e:  # trimesh raises many kinds on bad files
            raise AssetError(f"{obj}: unreadable mesh ({type(e).__name__}: {e})") from e
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise AssetError(f"{obj}: holds no triangles")
        mesh.apply_translation(-mesh.vertices.mean(axis=0))  # docs/task.md#objects: centred at the vertex mean
        return ObjectAsset(name, mesh, surface_points(mesh), None, DEFAULT_DENSITY, "mesh", str(obj))
    if npy.is_file():
        try:
            pts = np.load(str(npy)).astype(np.float64)
        except Exception as e:
            raise AssetError(f"{npy}: unreadable point file ({type(e).__name__}: {e})") from e
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.isfinite(pts).all():
            raise AssetError(f"{npy}: expected finite points [P >= 4, 3], found shape {pts.shape}")
        hull = trimesh.Trimesh(pts).convex_hull
        return ObjectAsset(name, hull, pad_points(pts.astype(np.float32)), None, DEFAULT_DENSITY, "points_proxy", str(npy))
    raise AssetError(f"{folder}: neither {obj.name} nor {npy.name} found for object {name!r}")


def _load_real(name: str, root: str, density: float | None) -> ObjectAsset:
    a = _load_real_cached(name, root)
    return ObjectAsset(a.name, a.mesh, a.points, None, density or a.density, a.kind, a.source)
