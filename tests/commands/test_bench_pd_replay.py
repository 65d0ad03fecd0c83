# SPDX-License-Identifier: MIT
"""``dreamwarp bench pd-replay``: the open-loop PD replay of clips, SMPL-X and the G1 (retargeted by IK)."""

from __future__ import annotations

import json

import pytest

from dreamwarp.cli import main


def _doc(capsys) -> dict:
    out = capsys.readouterr().out
    return json.loads(out[out.index("{"):])


@pytest.fixture
def pushing_dir(tmp_path, omomo_dir):
    (tmp_path / "sub2_largetable_000.pt").symlink_to(omomo_dir / "sub2_largetable_000.pt")
    return tmp_path


@pytest.mark.slow
def test_g1_replays_its_ik_retargeting_of_a_pushing_clip(capsys, pushing_dir, assets_dir):
    """12 frames of sub2_largetable_000 on the G1: the PD replay starts at the IK's pose and stays near it (measured
    2.7 cm over these frames; 62 cm over 150 frames, when open-loop tracking has drifted)."""
    assert main(["bench", "pd-replay", str(pushing_dir), "--robot", "g1", "--assets", str(assets_dir),
                 "--max-frames", "12", "--ik-iterations", "150", "--json"]) == 0
    doc = _doc(capsys)
    assert doc["robot"] == "g1"
    (row,) = doc["clips"]
    assert row["robot"] == "G1" and row["object"] == "largetable" and row["frames"] == 12
    assert 1 <= row["frames_tracked"] <= row["frames_up"] <= 12
    assert row["ik_fit_cm"] < 5.0 and row["ik_iterations"] == 150
    assert row["key_body_err_vs_ik_cm"] < 6.0, row  # PD targets = the IK's angles, reset to its first frame
    # all frames up: both errors are means over the same frames, so the triangle inequality bounds their gap
    if row["frames_up"] == 12:
        assert abs(row["key_body_err_cm"] - row["ik_vs_reference_cm"]) <= row["key_body_err_vs_ik_cm"] + 1e-3
    assert doc["summary"]["frames"] == 12 and doc["summary"]["clips"] == 1


@pytest.mark.slow
def test_smplx_replay_of_the_same_clip(capsys, pushing_dir, assets_dir):
    assert main(["bench", "pd-replay", str(pushing_dir), "--assets", str(assets_dir), "--max-frames", "8", "--json"]) == 0
    doc = _doc(capsys)
    (row,) = doc["clips"]
    assert doc["robot"] == "smplx" and row["frames"] == 8 and 1 <= row["frames_tracked"] <= row["frames_up"] <= 8
    assert "ik_fit_cm" not in row
    assert 0.0 <= row["key_body_err_cm"] < 50.0


@pytest.mark.slow
def test_g1_ik_replays_its_reference_fit_solved_once(capsys, pushing_dir, assets_dir, fast_ik):
    """``--robot g1-ik``: the replayed fit is the env's reference (one fit, through the motion cache); a second run
    reads it from the cache."""
    argv = ["bench", "pd-replay", str(pushing_dir), "--robot", "g1-ik", "--assets", str(assets_dir), "--max-frames", "8",
            "--json"]
    assert main(argv) == 0
    (row,) = _doc(capsys)["clips"]
    assert row["robot"] == "G1-ik" and not row["ik_from_cache"]
    assert row["ik_vs_reference_cm"] < 1e-3, row  # the reference's key bodies are the replayed fit's
    assert len(list(fast_ik.glob("*.npz"))) == 1
    assert main(argv) == 0
    (again,) = _doc(capsys)["clips"]
    assert again["ik_from_cache"] and again["ik_fit_cm"] == pytest.approx(row["ik_fit_cm"])
