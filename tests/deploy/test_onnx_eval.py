# SPDX-License-Identifier: MIT
"""``dreamwarp eval --policy policy.onnx`` runs the closed loop through onnxruntime and scores what ``dreamwarp eval``
of the checkpoint scores (Succ, Time, E_r, E_o, per clip and overall; docs/deployment.md): the session's tiny teacher,
a tiny world-model student whose filter samples its posterior, each clip twice with its own camera jitter, and (long
tier) a CNN student. The short box clips of the student-run tests keep each evaluation to seconds."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from students import DEPLOY_EXTRA

pytest.importorskip("onnx", reason=DEPLOY_EXTRA)
pytest.importorskip("onnxruntime", reason=DEPLOY_EXTRA)

sys.path.insert(0, str(Path(__file__).parents[1] / "learn"))  # the student-run tests' short clips
from test_student_run import _short_clips  # noqa: E402

from dreamwarp.cli import main  # noqa: E402
from dreamwarp.learn.runners.checkpoint import latest_checkpoint  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")
ERR_TOL_CM = 1e-3  # float32 policies whose actions agree to 1e-5: errors equal to well below a micrometre of drift


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> Path:
    return _short_clips(tmp_path_factory.mktemp("deploy_eval") / "clips", frames=16)


def _eval_both(ckpt: Path, clips: Path, tmp: Path, *extra: str) -> tuple[dict, dict]:
    """summary.json of ``dreamwarp eval CKPT`` and of ``dreamwarp eval --policy`` its ONNX export, same settings."""
    onnx = tmp / "policy.onnx"
    assert main(["export", str(ckpt), "--format", "onnx", "--out", str(onnx)]) == 0
    assert main(["eval", str(ckpt), "--data", str(clips), "--out", str(tmp / "ckpt"), *extra]) == 0
    assert main(["eval", "--policy", str(onnx), "--data", str(clips), "--out", str(tmp / "onnx"), *extra]) == 0
    return tuple(json.loads((tmp / d / "summary.json").read_text()) for d in ("ckpt", "onnx"))


def _same_scores(a: dict, b: dict) -> None:
    assert [c["name"] for c in a["clips"]] == [c["name"] for c in b["clips"]] and a["clips"]
    for ca, cb in zip(a["clips"], b["clips"]):
        assert (ca["steps"], ca["success"], ca["runs"]) == (cb["steps"], cb["success"], cb["runs"]), ca["name"]
        for k in ("human_error_cm", "object_error_cm"):
            assert math.isclose(ca[k], cb[k], abs_tol=ERR_TOL_CM), (ca["name"], k, ca[k], cb[k])
    for row in a["summary"]:
        ra, rb = a["summary"][row], b["summary"][row]
        assert (ra["clips"], ra["success_rate"], ra["time"]) == (rb["clips"], rb["success_rate"], rb["time"])
        assert math.isclose(ra["e_r_cm"], rb["e_r_cm"], abs_tol=ERR_TOL_CM)
        assert math.isclose(ra["e_o_cm"], rb["e_o_cm"], abs_tol=ERR_TOL_CM)


@pytest.mark.slow
def test_teacher_onnx_eval_equals_the_checkpoints(tiny_teacher_run, clips, tmp_path, capsys):
    a, b = _eval_both(latest_checkpoint(tiny_teacher_run), clips, tmp_path)
    _same_scores(a, b)
    assert a["summary"]["all"]["clips"] == 2 and all(c["steps"] > 0 for c in a["clips"])
    assert "| box | 2 |" in capsys.readouterr().out
    assert b["meta"]["checkpoint"].endswith("policy.onnx")
    # one of the two, not both and not neither
    assert main(["eval", str(latest_checkpoint(tiny_teacher_run)), "--policy", str(tmp_path / "policy.onnx")]) == 2
    assert main(["eval", "--policy", str(latest_checkpoint(tiny_teacher_run))]) == 2
    assert "expected an .onnx file" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("features", ["wm", pytest.param("cnn", marks=pytest.mark.long)])  # cnn: one more env, long tier
def test_student_onnx_eval_equals_the_checkpoints(student_ckpt, clips, tmp_path, features):
    """The world-model student samples its posterior (the run's filter setting): both loops draw the same uniforms
    (evaluate_policy seeds torch's generator with the run's seed; the ONNX adapter draws in sample_onehot's order)."""
    ckpt = student_ckpt(features)
    a, b = _eval_both(ckpt, clips, tmp_path, "--repeats", "2")
    _same_scores(a, b)
    assert all(c["runs"] == 2 for c in a["clips"])
