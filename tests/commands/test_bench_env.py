# SPDX-License-Identifier: MIT
"""``dreamwarp bench env``: the task step's throughput and its per-phase profile (CPU, 2 envs)."""

from __future__ import annotations

import json

import pytest

from dreamwarp.cli import main


@pytest.mark.slow
def test_bench_env_json_with_profile(capsys):
    assert main(["bench", "env", "--num-envs", "2", "--steps", "2", "--profile", "--json"]) == 0
    out = capsys.readouterr().out
    doc = json.loads(out[out.index("{"):])
    (row,) = doc["results"]
    assert row["num_envs"] == 2 and row["object"] == "box"
    assert row["env_steps_per_s"] == pytest.approx(2e3 / row["step_ms"])
    prof = row["profile_ms"]
    for phase in ("sim_step", "contact_features", "sim_state_ig", "reference", "reward", "terminations", "observe", "reset", "reset_observe"):
        assert prof[phase] > 0.0, phase
    # on the CPU physics dominates the step (BENCHMARKS.md: about 80 % at 16 envs)
    assert max(prof, key=prof.get) == "sim_step"
    assert row["profiled_step_ms"] == pytest.approx(sum(prof.values()), rel=1e-3)
