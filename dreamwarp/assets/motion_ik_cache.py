# SPDX-License-Identifier: MIT
"""A disk cache of clips retargeted to a URDF robot (:func:`dreamwarp.assets.motion_ik.retarget_clips`).

IK of a 150-frame clip takes ~20-70 s on a 2-core CPU, so a ``reference_mode="ik"`` motion library (the robots
``g1-ik`` / ``g1-nohands-ik``) reads each clip's motion from ``$DREAMWARP_CACHE/motion_ik`` (default
``~/.cache/dreamwarp/motion_ik``, beside the hull cache of :mod:`dreamwarp.assets.hull_simplify`). One ``.npz``
per clip, named by the SHA-256 of the clip's tensors, the robot file's bytes, the spec fields the retargeting
reads, the :class:`MotionIKConfig` and :data:`FORMAT_VERSION`; written to a temp file and ``os.replace``-d, so
parallel workers never read half a file. A file that cannot be read (or does not fit the clip) is logged as a
warning and recomputed. The clips missing from the cache are retargeted together in one IK solve.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from dreamwarp.assets.g1 import UrdfRobotSpec
from dreamwarp.assets.motion_ik import MotionIKConfig, RetargetedMotion, retarget_clips
from dreamwarp.assets.npz_cache import cache_root, save_npz_atomic

log = logging.getLogger(__name__)

FORMAT_VERSION = "motion-ik-v1"  # part of the key: bump when motion_ik's output or this file layout changes
DEFAULT_IK_CONFIG = MotionIKConfig()  # what a motion library retargets with (tests monkeypatch fewer iterations)
_ARRAYS = ("root_pos", "root_quat", "joint_q", "targets", "key_pos")
# spec fields the retargeting reads beyond the robot file (motion_ik.key_targets / solve_ik)
_SPEC_FIELDS = ("key_body_ids", "clip_body_ids", "foot_body_ids", "dof_joint_names", "dof_lo", "dof_hi", "init_dof",
                "init_root_height", "reference_xy_scale")


def default_cache_dir() -> Path:
    """``$DREAMWARP_CACHE/motion_ik`` if set, else ``~/.cache/dreamwarp/motion_ik``."""
    return cache_root("motion_ik")


def cache_key(spec: UrdfRobotSpec, clip, cfg: MotionIKConfig) -> str:
    """Hex SHA-256 of the clip's tensors (names, dtypes, shapes, values) and fps, the robot file's bytes, the spec
    fields of :data:`_SPEC_FIELDS`, the config and :data:`FORMAT_VERSION`."""
    h = hashlib.sha256()
    for f in dataclasses.fields(clip):
        x = getattr(clip, f.name)
        if isinstance(x, torch.Tensor):
            a = x.detach().cpu().contiguous()
            h.update(f"{f.name}:{a.dtype}:{tuple(a.shape)}".encode())
            h.update(a.numpy().tobytes())
    h.update(repr(float(clip.fps)).encode())
    h.update(Path(spec.urdf).read_bytes())
    h.update(json.dumps({k: getattr(spec, k) for k in _SPEC_FIELDS}, sort_keys=True).encode())
    h.update(json.dumps(dataclasses.asdict(cfg), sort_keys=True).encode())
    h.update(FORMAT_VERSION.encode())
    return h.hexdigest()


def _save(path: Path, m: RetargetedMotion) -> None:
    save_npz_atomic(path, **{k: getattr(m, k).detach().cpu().numpy() for k in _ARRAYS}, fps=np.float64(m.fps),
                    name=np.array(m.name), info=np.array(json.dumps(m.info)))


def _load(path: Path, spec: UrdfRobotSpec, clip, device: torch.device) -> RetargetedMotion:
    """The motion in ``path``; ValueError naming the file when its arrays do not fit ``clip`` and ``spec``."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: torch.as_tensor(z[k], dtype=torch.float32) for k in _ARRAYS}
        fps, info = float(z["fps"]), json.loads(str(z["info"]))
    t, k, d = clip.num_frames, len(spec.key_body_ids), spec.num_dofs
    want = {"root_pos": (t, 3), "root_quat": (t, 4), "joint_q": (t, d), "targets": (t, k, 3), "key_pos": (t, k, 3)}
    for name, shape in want.items():
        if tuple(arrays[name].shape) != shape:
            raise ValueError(f"{path}: {name} has shape {tuple(arrays[name].shape)}, clip {clip.name} needs {shape}")
        if not torch.isfinite(arrays[name]).all():
            raise ValueError(f"{path}: {name} holds non-finite values")
    return RetargetedMotion(clip.name, **{n: a.to(device) for n, a in arrays.items()}, fps=fps, info=info)


def retargeted_motions(spec: UrdfRobotSpec, clips: Sequence, cfg: MotionIKConfig | None = None,
                       cache_dir: str | Path | None = None, *, use_cache: bool = True) -> list[RetargetedMotion]:
    """Each clip retargeted to ``spec`` (on the clips' device), from the cache or solved (all misses in one
    :func:`retarget_clips` call) and stored. ``cfg`` None: :data:`DEFAULT_IK_CONFIG` (read at call time)."""
    cfg = cfg or DEFAULT_IK_CONFIG
    if not clips:
        raise ValueError("retargeted_motions needs at least one clip")
    root = Path(cache_dir or default_cache_dir())
    paths = [root / f"{cache_key(spec, c, cfg)}.npz" for c in clips]
    out: list[RetargetedMotion | None] = [None] * len(clips)
    for i, (c, p) in enumerate(zip(clips, paths, strict=True)):
        if use_cache and p.is_file():
            try:
                out[i] = _load(p, spec, c, c.root_pos.device)
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:  # corrupt or foreign: recompute
                log.warning("ignoring unreadable retargeted-motion cache %s (%s: %s)", p, type(e).__name__, e)
    todo = [i for i, m in enumerate(out) if m is None]
    if todo:
        log.info("retargeting %d clip(s) to %s by IK (%d iterations, %d frames)", len(todo), spec.name, cfg.iterations,
                 sum(clips[i].num_frames for i in todo))
        for i, m in zip(todo, retarget_clips(spec, [clips[i] for i in todo], cfg), strict=True):
            out[i] = m
            if use_cache:
                _save(paths[i], m)
    return out  # type: ignore[return-value]
