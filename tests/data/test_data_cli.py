# SPDX-License-Identifier: MIT
"""``dreamwarp data check`` and ``dreamwarp data synth`` through the CLI entry point."""

from __future__ import annotations

import json

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.data.clip import load_clip
from dreamwarp.data.synth import default_clips


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def _row(text: str, first: str) -> list[str]:
    return next(line.split() for line in text.splitlines() if line.split()[:1] == [first])


def test_check_embedded(capsys):
    rc, out, _ = _run(capsys, "data", "check")
    assert rc == 0
    assert "embedded default clips (seed 0)" in out
    frames = {c.object_name: 0 for c in default_clips()}
    for c in default_clips():
        frames[c.object_name] += c.num_frames
    assert _row(out, "box")[1:3] == ["4", str(frames["box"])]
    assert _row(out, "chair")[1:3] == ["2", str(frames["chair"])]
    assert _row(out, "total")[1] == "6" and _row(out, "total")[-1] == "sub0"
    rc, out, _ = _run(capsys, "data", "check", "--json")
    rep = json.loads(out)
    assert rc == 0 and rep["valid"] and rep["invalid"] == []
    assert rep["objects"]["box"]["clips"] == 4 and rep["total"]["frames"] == sum(frames.values())
    assert rep["total"]["duration_s"] == round(sum(c.duration for c in default_clips()), 3)


@pytest.mark.slow
def test_synth_writes_loadable_clips(capsys, tmp_path):
    out_dir = tmp_path / "synth"
    rc, out, _ = _run(capsys, "data", "synth", "--out", str(out_dir), "--seed", "3")
    assert rc == 0 and "wrote 6 clips" in out
    names = sorted(p.name for p in out_dir.glob("*.pt"))
    assert names == ["sub0_box_000.pt", "sub0_box_001.pt", "sub0_box_002.pt", "sub0_box_003.pt", "sub0_chair_000.pt", "sub0_chair_001.pt"]
    for c in default_clips(3):  # the files hold the embedded clips (quaternions re-normalised on load: ~1 ulp)
        assert torch.allclose(load_clip(out_dir / f"{c.name}.pt").to_tensor(), c.to_tensor(), rtol=0, atol=1e-6)
    raw = torch.load(str(out_dir / "sub0_box_000.pt"), weights_only=True)
    assert isinstance(raw, torch.Tensor) and raw.shape[1] == 591 and raw.dtype == torch.float32  # the InterMimic format
    rc, out, _ = _run(capsys, "data", "check", str(out_dir), "--json")
    assert rc == 0 and json.loads(out)["total"]["clips"] == 6


def test_check_folder_with_a_corrupt_file(capsys, tmp_path):
    rc, _, _ = _run(capsys, "data", "synth", "--out", str(tmp_path))
    assert rc == 0
    data = (tmp_path / "sub0_box_001.pt").read_bytes()
    bad = tmp_path / "sub0_box_009.pt"
    bad.write_bytes(data[: len(data) // 3])
    rc, out, _ = _run(capsys, "data", "check", str(tmp_path))
    assert rc == 1
    assert f"{bad}: unreadable or truncated file" in out
    assert "--skip-invalid" in out and not any(line.startswith("total") for line in out.splitlines())  # the load fails
    rc, out, _ = _run(capsys, "data", "check", str(tmp_path), "--skip-invalid")
    assert rc == 1  # still invalid, but the valid clips are reported
    assert _row(out, "total")[1] == "6" and _row(out, "box")[1] == "4"
    assert f"{bad}: unreadable or truncated file" in out
    rc, out, _ = _run(capsys, "data", "check", str(tmp_path), "--json", "--skip-invalid")
    rep = json.loads(out)
    assert rc == 1 and not rep["valid"] and rep["total"]["clips"] == 6
    assert [i["path"] for i in rep["invalid"]] == [str(bad)] and "truncated" in rep["invalid"][0]["problem"]


def test_check_reports_every_bad_file_and_missing_paths(capsys, tmp_path):
    torch.save(torch.zeros(3, 100), str(tmp_path / "sub1_box_000.pt"))
    torch.save({"a": torch.zeros(3)}, str(tmp_path / "sub1_box_001.pt"))
    rc, out, _ = _run(capsys, "data", "check", str(tmp_path), "--skip-invalid")
    assert rc == 1 and "no valid clip" in out
    assert "sub1_box_000.pt: expected 591 columns, found 100" in out and "sub1_box_001.pt: expected one torch.Tensor, found dict" in out
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, out, _ = _run(capsys, "data", "check", str(empty))
    assert rc == 1 and "folder holds no .pt clip files" in out
    rc, out, _ = _run(capsys, "data", "check", str(tmp_path / "missing.pt"))
    assert rc == 1 and "no such file or folder" in out


def test_usage_errors(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    rc, _, err = _run(capsys, "data", "synth", "--out", str(f))
    assert rc == 2 and "not a folder" in err
    rc, _, err = _run(capsys, "data", "check", str(tmp_path), "--seed", "2")
    assert rc == 2 and "--seed applies to the embedded clips only" in err


def test_check_real_clips(capsys, omomo_dir):
    rc, out, _ = _run(capsys, "data", "check", str(omomo_dir), "--json")
    rep = json.loads(out)
    assert rc == 0 and rep["valid"]
    assert {k: v["clips"] for k, v in rep["objects"].items()} == {
        "largebox": 4, "largetable": 14, "plasticbox": 5, "smallbox": 5, "suitcase": 6, "woodchair": 8}
    assert rep["total"]["frames"] == 7956 and rep["total"]["subjects"] == ["sub2", "sub8"]
