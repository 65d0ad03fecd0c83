# SPDX-License-Identifier: MIT
"""Shared simulator fixture (one Newton build + MuJoCo-Warp JIT per session); the host-sync guard is in tests/conftest.py."""

from __future__ import annotations

import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # Warp 1.20: quiet is gone; silences module-load lines


@pytest.fixture(scope="session")
def chair_sim():
    """3 worlds of humanoid + procedural chair on the CPU, MuJoCo-Warp (the default solver)."""
    from dreamwarp.assets.objects import get_object
    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.simulator import Simulator

    return Simulator(SimConfig(device="cpu", num_worlds=3), get_object("chair"))
