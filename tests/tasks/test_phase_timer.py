# SPDX-License-Identifier: MIT
"""PhaseTimer: off it costs nothing and records nothing; on it accumulates per-phase time (a fake clock here)."""

from __future__ import annotations

from dreamwarp.tasks import phase_timer
from dreamwarp.tasks.phase_timer import PhaseTimer


class FakeClock:
    """perf_counter stand-in: each phase's body advances it by a chosen amount."""

    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        return self.now


def test_disabled_records_nothing(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(phase_timer, "time", clock)
    t = PhaseTimer("cpu")
    with t("a"):
        clock.now += 1.0
    assert t.mean_ms() == {} and t.calls == {}


def test_enabled_accumulates_per_call_means(monkeypatch):
    clock = FakeClock()
    monkeypatch.setattr(phase_timer, "time", clock)
    t = PhaseTimer("cpu", enabled=True)
    for dt in (0.020, 0.030):
        with t("slow"):
            clock.now += dt
    with t("fast"):
        clock.now += 0.001
    clock.now += 5.0  # time between phases is not counted
    ms = t.mean_ms()
    assert t.calls == {"slow": 2, "fast": 1}
    assert abs(ms["slow"] - 25.0) < 1e-9 and abs(ms["fast"] - 1.0) < 1e-9
    try:  # a phase that raises still counts
        with t("fast"):
            clock.now += 0.003
            raise KeyError("x")
    except KeyError:
        pass
    assert t.calls["fast"] == 2 and abs(t.mean_ms()["fast"] - 2.0) < 1e-9
    t.reset()
    assert t.mean_ms() == {}
