# SPDX-License-Identifier: MIT
"""``dreamwarp bench env --graph-step``: the same env timed again on the graph-step path (on the CPU the static-buffer
path runs eagerly, so nothing is captured and no capture failed); fake clocks give known figures."""

from __future__ import annotations

import json
import types

import pytest

import dreamwarp.commands._bench_env as bench_env
from dreamwarp.cli import main


def _clock(times: list[float]):
    it = iter(times)
    return types.SimpleNamespace(perf_counter=lambda: next(it))


@pytest.mark.slow
def test_bench_env_graph_step_row(capsys, monkeypatch):
    # plain: build 0 -> 1, warm-up 2 -> 3, 4 steps 4 -> 5 (250 ms a step); graph step: warm-up 6 -> 8, 4 steps 10 -> 10.4
    monkeypatch.setattr(bench_env, "time", _clock([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 10.4]))
    assert main(["bench", "env", "--num-envs", "2", "--steps", "4", "--graph-step", "--json"]) == 0
    out = capsys.readouterr().out
    (row,) = json.loads(out[out.index("{"):])["results"]
    assert row["step_ms"] == pytest.approx(250.0)
    g = row["graph_step"]
    assert g == {"captured": False, "failed": None, "warmup_s": 2.0, "step_ms": pytest.approx(100.0),
                 "env_steps_per_s": pytest.approx(20.0)}
