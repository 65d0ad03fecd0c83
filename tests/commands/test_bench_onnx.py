# SPDX-License-Identifier: MIT
"""``dreamwarp bench onnx``: the exported step timed in onnxruntime beside its torch step, on the session's tiny teacher."""

from __future__ import annotations

import json

import pytest

from dreamwarp.cli import main

pytest.importorskip("onnxruntime", reason="needs the deploy extra: pip install -e \".[deploy]\"")


def test_bench_onnx_times_both_runtimes_on_the_same_inputs(tiny_teacher_run, capsys):
    assert main(["bench", "onnx", str(tiny_teacher_run), "--steps", "5", "--warmup", "2", "--rows", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "teacher" and doc["rows"] == 3
    assert doc["onnxruntime_ms"] > 0 and doc["torch_ms"] > 0
    assert doc["torch_over_onnxruntime"] == pytest.approx(doc["torch_ms"] / doc["onnxruntime_ms"], rel=0.02)
    assert doc["max_action_diff"] < 1e-5 and 0 < doc["onnx_mib"] < 16
