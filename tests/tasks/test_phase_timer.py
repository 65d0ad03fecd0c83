# SPDX-License-Identifier: MIT
"""PhaseTimer: off it costs nothing and records nothing; on it accumulates per-phase wall time."""

from __future__ import annotations

import time

from dreamwarp.tasks.phase_timer import PhaseTimer


def test_disabled_records_nothing():
    t = PhaseTimer("cpu")
    with t("a"):
        pass
    assert t.mean_ms() == {}


def test_enabled_accumulates_per_call_means():
    t = PhaseTimer("cpu", enabled=True)
    for _ in range(2):
        with t("sleep"):
            time.sleep(0.02)
    with t("fast"):
        pass
    ms = t.mean_ms()
    assert t.calls["sleep"] == 2 and 19.0 <= ms["sleep"] < 60.0
    assert ms["fast"] < 5.0
    t.reset()
    assert t.mean_ms() == {}
