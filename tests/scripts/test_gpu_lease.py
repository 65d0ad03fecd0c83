# SPDX-License-Identifier: MIT
"""``scripts/gpu_lease.sh`` end to end on the CPU: two leases back to back, the second carrying what the first brought
back (its continuation export in parts and the kernel caches) and continuing the teacher from it."""

from __future__ import annotations

import json
import os
import subprocess
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "gpu_lease.sh"

pytestmark = [pytest.mark.long, pytest.mark.timeout(1200)]


def _lease(tmp: Path, name: str, carry: Path | None) -> tuple[Path, dict]:
    """One lease in tmp/name: start (teacher only, tiny preset on the CPU, 3 minutes: 30 s of training), collect into
    tmp/name-out; returns the out folder and the unpacked results folder's timings by stage."""
    env = {**os.environ, "LEASE_DIR": str(tmp / name), "WARP_CACHE_PATH": str(tmp / name / "warp"),
           "TORCHINDUCTOR_CACHE_DIR": str(tmp / name / "inductor")}
    args = ["bash", str(SCRIPT), "start", "--minutes", "3", "--skip", "tests,sim,train", "--device", "cpu",
            "--preset", "tiny", "--num-envs", "8", "--iterations", "1000", "--object", "box"]
    if carry is not None:
        args += ["--carry", str(carry)]
    subprocess.run(args, cwd=ROOT, env=env, check=True, timeout=60)
    out = tmp / f"{name}-out"
    out.mkdir()
    done = subprocess.run(["bash", str(SCRIPT), "collect", "--wait", "900"], cwd=ROOT, env={**env, "OUT": str(out)},
                          capture_output=True, text=True, timeout=1000)
    assert done.returncode == 0, done.stderr
    res = tmp / f"{name}-results"
    with tarfile.open(out / "results.tgz") as t:
        t.extractall(res, filter="data")
    timings = {r["stage"]: r for r in map(json.loads, (res / "timings.jsonl").read_text().splitlines())}
    return out, {"dir": res, **timings}


def test_two_leases_continue_one_teacher(tmp_path):
    out1, first = _lease(tmp_path, "l1", None)
    res1 = first["dir"]
    assert (res1 / "DONE").is_file() and json.loads((res1 / "env.json").read_text())["dreamwarp"]
    for stage in ("teacher", "export", "eval"):
        assert first[stage]["status"] == "rc=0", (stage, (res1 / "lease.log").read_text())
    assert first["teacher_first_iteration"]["seconds"] <= first["teacher"]["seconds"]
    parts = sorted(out1.glob("teacher_init.pt.*"))
    assert parts and all(p.stat().st_size <= 16 * 2**20 for p in parts) and sorted(out1.glob("caches.tgz.*"))
    assert len(list(out1.iterdir())) <= 8  # what one device call can bring back
    rows1 = [json.loads(line)["iteration"] for line in (res1 / "metrics.jsonl").read_text().splitlines()]
    summary = json.loads((res1 / "eval" / "summary.json").read_text())
    assert summary["summary"]["all"]["clips"] > 0

    # the next lease: its CARRY folder holds what the first brought back
    carry = tmp_path / "carry"
    carry.mkdir()
    for p in out1.iterdir():
        if p.name.startswith(("teacher_init.pt.", "caches.tgz.")):
            (carry / p.name).write_bytes(p.read_bytes())
    _, second = _lease(tmp_path, "l2", carry)
    res2 = second["dir"]
    log = (res2 / "lease.log").read_text()
    assert second["teacher"]["status"] == "rc=0", log
    assert "kernel caches restored" in log and "--init-from" in log
    rows2 = [json.loads(line)["iteration"] for line in (res2 / "metrics.jsonl").read_text().splitlines()]
    assert rows2 and rows2[0] == rows1[-1] + 1  # the second lease goes on where the first stopped
