# SPDX-License-Identifier: MIT
"""``dreamwarp bench env``: the task step's throughput and its per-phase profile (CPU, 2 envs).

The clocks are fakes, so the figures are known in advance: no wall-clock assertion.
"""

from __future__ import annotations

import json
import types

import pytest

import dreamwarp.commands._bench_env as bench_env
from dreamwarp.cli import main
from dreamwarp.tasks import phase_timer

PHASES = ("sim_step", "contact_features", "sim_state_ig", "reference", "reward", "terminations", "observe",
          "psi_record", "reset", "reset_observe")


def _clock(times: list[float]):
    """A perf_counter returning ``times`` in order."""
    it = iter(times)
    return types.SimpleNamespace(perf_counter=lambda: next(it))


class _TickClock:
    """perf_counter advancing 2 ms per call: every timed phase lasts 2 ms per call."""

    def __init__(self) -> None:
        self.now = 0.0

    def perf_counter(self) -> float:
        self.now += 0.002
        return self.now


@pytest.mark.slow
def test_bench_env_json_with_profile(capsys, monkeypatch):
    # build 0 -> 1.5 s, warm-up 10 -> 13 s, 4 timed steps 20 -> 21 s: 250 ms a step, 2 envs -> 8 env-steps/s
    monkeypatch.setattr(bench_env, "time", _clock([0.0, 1.5, 10.0, 13.0, 20.0, 21.0]))
    monkeypatch.setattr(phase_timer, "time", _TickClock())
    assert main(["bench", "env", "--num-envs", "2", "--steps", "4", "--profile", "--json"]) == 0
    out = capsys.readouterr().out
    doc = json.loads(out[out.index("{"):])
    (row,) = doc["results"]
    assert row["num_envs"] == 2 and row["object"] == "box" and row["steps"] == 4 and row["groups"] == ["teacher"]
    assert row["build_s"] == 1.5 and row["warmup_s"] == 3.0
    assert row["step_ms"] == pytest.approx(250.0) and row["env_steps_per_s"] == pytest.approx(8.0)
    assert 0.0 <= row["resets_per_step"] <= 2.0
    # every phase of HoiEnv.step is timed, 2 ms per call; "terminations" is timed in two pieces per step
    prof = row["profile_ms"]
    assert set(prof) == set(PHASES), sorted(prof)
    for phase in PHASES:
        assert prof[phase] == pytest.approx(4.0 if phase == "terminations" else 2.0), phase
    # ms per step add up to the profiled step: 9 phases x 2 ms + terminations 2 x 2 ms
    assert row["profiled_step_ms"] == pytest.approx(22.0)
