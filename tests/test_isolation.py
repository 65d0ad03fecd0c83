# SPDX-License-Identifier: MIT
"""The suite's own isolation: the on-disk caches are the run's (conftest), and a process group's rendezvous port is
held by the test process from the moment it is chosen (tests/learn/ranks.py)."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "learn"))


def test_the_caches_are_the_runs_own(_private_cache):
    from dreamwarp.assets import convex_decomposition, hull_simplify, motion_ik_cache

    for module, kind in ((hull_simplify, "hulls"), (convex_decomposition, "coacd"), (motion_ik_cache, "motion_ik")):
        folder = module.default_cache_dir()
        assert folder == _private_cache / kind
        assert Path.home() / ".cache" not in folder.parents


def test_a_rendezvous_port_is_held_until_the_block_ends():
    from ranks import rendezvous

    with rendezvous() as a, rendezvous() as b:
        assert a != b and a > 0
        with socket.socket() as s, pytest.raises(OSError):  # nobody else can take it meanwhile
            s.bind(("127.0.0.1", a))
