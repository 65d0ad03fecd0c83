# SPDX-License-Identifier: MIT
"""Shared fixtures: the ../shared folder (real clips and assets) is optional; tests skip without it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("DREAMWARP_SHARED", ROOT.parent / "shared"))


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"needs {path} (the project's ../shared folder with the OMOMO clips and assets); not present here")
    return path


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return _need(SHARED)


@pytest.fixture(scope="session")
def omomo_dir() -> Path:
    return _need(SHARED / "data" / "omomo")


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    return _need(SHARED / "assets")


@pytest.fixture(scope="session")
def smplx_xml() -> Path:
    return _need(SHARED / "assets" / "smplx" / "omomo.xml")
