# SPDX-License-Identifier: MIT
"""Atomic ``.npz`` writes for the on-disk caches (hulls, CoACD pieces, retargeted motions).

A cache file is written to a temporary file in its folder and ``os.replace``-d over the target, so a concurrent
reader (another pytest-xdist worker, another rank) sees either no file or a whole one, never half a file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def save_npz_atomic(path: Path, **arrays: Any) -> None:
    """``np.savez(path, **arrays)``, atomically (see the module docstring); creates the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def cache_root(kind: str) -> Path:
    """A cache's folder: ``$DREAMWARP_CACHE/<kind>`` if set, else ``~/.cache/dreamwarp/<kind>``."""
    root = os.environ.get("DREAMWARP_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "dreamwarp") / kind
