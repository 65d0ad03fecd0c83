# SPDX-License-Identifier: MIT
"""scripts/rerun_screenshot.py without a viewer: the default frame and the errors on bad input."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "rerun_screenshot.py"


@pytest.fixture(scope="module")
def shot():
    spec = importlib.util.spec_from_file_location("rerun_screenshot", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_default_frame_is_the_middle_of_the_frame_timeline(shot):
    tl = [SimpleNamespace(name="time", start=0, end=10**9), SimpleNamespace(name="frame", start=4, end=23)]
    assert shot.middle_frame(tl) == 13
    assert shot.middle_frame([SimpleNamespace(name="frame", start=None, end=None)]) == 0


def test_bad_input_is_named(shot, tmp_path):
    with pytest.raises(SystemExit, match="nope.rrd: no such recording"):
        shot.main([str(tmp_path / "nope.rrd"), "--out", str(tmp_path / "x.png")])
    rrd = tmp_path / "r.rrd"
    rrd.write_bytes(b"")
    with pytest.raises(SystemExit, match="--size '1400': expected WxH"):
        shot.main([str(rrd), "--out", str(tmp_path / "x.png"), "--size", "1400"])
