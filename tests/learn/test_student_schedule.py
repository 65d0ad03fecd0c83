# SPDX-License-Identifier: MIT
"""The c_RL ramp (docs/student.md#losses-and-schedule): 0 up to iteration 5000, then linear over 2000 iterations to 0.10."""

from __future__ import annotations

import pytest

from dreamwarp.learn.algorithms.rl_schedule import RLCoefSchedule


def test_dreammimic_ramp():
    s = RLCoefSchedule()
    assert [s(i) for i in (0, 4999, 5000)] == [0.0, 0.0, 0.0]
    assert s(5001) == pytest.approx(0.1 / 2000)
    assert s(6000) == pytest.approx(0.05)
    assert s(7000) == pytest.approx(0.10) and s(20000) == pytest.approx(0.10)


def test_scaled_and_step_ramps():
    tiny = RLCoefSchedule().scaled(1e-3)
    assert (tiny.warmup, tiny.ramp, tiny.final) == (5, 2, 0.10)
    assert [tiny(i) for i in (5, 6, 7, 8)] == pytest.approx([0.0, 0.05, 0.1, 0.1])
    step = RLCoefSchedule(warmup=0, ramp=0, final=0.2)
    assert (step(0), step(1)) == (0.0, 0.2)
    with pytest.raises(ValueError):
        RLCoefSchedule(ramp=-1)
    with pytest.raises(ValueError):
        RLCoefSchedule().scaled(0)
