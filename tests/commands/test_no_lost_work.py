# SPDX-License-Identifier: MIT
"""Issue 25, "no lost work and no dead ends", through the command line as a user runs it (``main()`` in this
process): Ctrl-C in train-wm saves and resumes, outputs are checked by writing before the work, a run that never
saved is not a run, a resume below the current step trains nothing and changes nothing, a truncated rollout chunk is
named before anything is written. Each case is a row of docs/errors.md (test_errors_table checks they agree)."""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the CLI helpers of test_cli_errors (import-mode=importlib)
from test_cli_errors import assert_user_error, dreamwarp  # noqa: E402, F401 - dreamwarp is a fixture

from dreamwarp.learn.rollouts.synthetic import write_synthetic_rollouts  # noqa: E402
from dreamwarp.learn.world_model.run import load_world_model  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory) -> Path:
    """The smallest rollouts the tiny world model trains on (2 envs x 10 steps, 16 px images)."""
    return write_synthetic_rollouts(tmp_path_factory.mktemp("roll") / "roll", steps=10, num_envs=2, prop_dim=12,
                                    action_dim=4, image_shape=(2, 16, 16), ig_dim=6)


def _wm(rollouts: Path, out: Path, *extra: str) -> list[str]:
    return ["train-wm", "--rollouts", str(rollouts), "--out", str(out), "--preset", "tiny", *extra]


def _signal_at_step(monkeypatch, at: int, sig: int = signal.SIGINT) -> None:
    """WMTrainer.train_step sends ``sig`` to this process in its ``at``-th call (counted from 1)."""
    from dreamwarp.learn.world_model.trainer import WMTrainer

    step, calls = WMTrainer.train_step, []

    def signalling(self, batch):
        calls.append(1)
        out = step(self, batch)
        if len(calls) == at:
            os.kill(os.getpid(), sig)
        return out

    monkeypatch.setattr(WMTrainer, "train_step", signalling)


# ------------------------------------------------------------------ train-wm: Ctrl-C saves, --resume continues
@pytest.mark.slow
def test_train_wm_ctrl_c_saves_and_resume_equals_an_uninterrupted_run(rollouts, tmp_path, monkeypatch, dreamwarp):
    full = dreamwarp(*_wm(rollouts, tmp_path / "full", "--steps", "4"))
    assert full.returncode == 0, full.stderr
    _signal_at_step(monkeypatch, 2)
    part = tmp_path / "part"
    stopped = dreamwarp(*_wm(rollouts, part, "--steps", "4"))
    assert stopped.returncode == 128 + signal.SIGINT, stopped.stderr
    last = stopped.stderr.strip().splitlines()[-1]
    assert last == f"SIGINT: stopped after step 2; saved {part / 'checkpoint.pt'}; continue with --resume", last
    assert not (part / "eval.json").exists() and not list(part.glob("*.tmp"))
    monkeypatch.undo()
    plain = dreamwarp(*_wm(rollouts, part, "--steps", "4"))  # a plain rerun is still refused: the run has a checkpoint
    assert_user_error(plain, "already holds a run", "--resume")
    resumed = dreamwarp("train-wm", "--rollouts", str(rollouts), "--out", str(part), "--steps", "4", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    a, ck_a = load_world_model(tmp_path / "full")
    b, ck_b = load_world_model(part)
    assert ck_a["step"] == ck_b["step"] == 4
    for (k, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(x, y), k  # the same batches, the same weights as the uninterrupted run


def test_train_wm_resume_below_the_current_step_changes_nothing(rollouts, tmp_path, dreamwarp):
    out = tmp_path / "run"
    assert dreamwarp(*_wm(rollouts, out, "--steps", "2")).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    proc = dreamwarp("train-wm", "--rollouts", str(rollouts), "--out", str(out), "--steps", "1", "--resume")
    assert_user_error(proc, "already at step 2", "--steps 1")
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_a_folder_holding_only_an_unstarted_config_is_not_a_run(rollouts, tmp_path, dreamwarp):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text('{"preset": "tiny"}')  # left by a run that stopped before its first save
    (out / "notes.txt").write_text("mine")
    resume = dreamwarp("train-wm", "--rollouts", str(rollouts), "--out", str(out), "--resume")
    assert_user_error(resume, "no checkpoint.pt to resume from", "never saved", "without --resume")
    fresh = dreamwarp(*_wm(rollouts, out, "--steps", "1"))
    assert fresh.returncode == 0, fresh.stderr
    assert json.loads((out / "config.json").read_text())["prop_dim"] == 12  # the new run's config
    assert (out / "checkpoint.pt").is_file() and (out / "notes.txt").read_text() == "mine"


# ------------------------------------------------------------------ outputs checked by writing, before the work
@pytest.mark.parametrize("argv, shown", [
    (["replay", "--out", "/proc/dreamwarp-x/r.rrd"], "--out /proc/dreamwarp-x/r.rrd"),
    (["scene", "author", "--object", "box", "--out", "/proc/dreamwarp-x.usda"], "--out /proc/dreamwarp-x.usda"),
    (["data", "synth", "--out", "/proc/dreamwarp-x"], "--out /proc/dreamwarp-x"),
    (["train-wm", "--rollouts", "/proc", "--out", "/proc/dreamwarp-x"], "--out /proc/dreamwarp-x"),
])
def test_an_output_that_cannot_be_created_is_refused_before_the_work(argv, shown, dreamwarp):
    if not Path("/proc/self").is_dir():
        pytest.skip("needs Linux's /proc (a folder no one can create files in, root included)")
    line = assert_user_error(dreamwarp(*argv), shown, "not writable")
    assert ".partial" not in line and "probe" not in line  # the user's path, not a temporary one


def test_a_truncated_rollout_chunk_is_named_before_anything_is_written(tmp_path, dreamwarp):
    roll = write_synthetic_rollouts(tmp_path / "roll", steps=10, num_envs=2, prop_dim=12, action_dim=4,
                                    image_shape=(2, 16, 16), ig_dim=6, chunk_steps=4)
    chunk = sorted(p for p in roll.iterdir() if p.suffix == ".pt")[-1]
    chunk.write_bytes(chunk.read_bytes()[: chunk.stat().st_size // 2])
    out = tmp_path / "run"
    assert_user_error(dreamwarp(*_wm(roll, out, "--steps", "1")), str(chunk))
    assert not out.exists()


# ------------------------------------------------------------------ the table of docs/errors.md
def test_errors_table_names_these_tests():
    """Every row of docs/errors.md names a test that exists (``tests/...py::name``), and every test of this module
    is a row of it, so the table and the tests stay one list."""
    import re

    text = (ROOT / "docs" / "errors.md").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("|") and "::" in ln]
    assert len(rows) >= 10, "docs/errors.md: no table rows"
    named = set()
    for row in rows:
        m = re.search(r"`(tests/[\w/]+\.py)::(\w+)`", row)
        assert m is not None, row
        path, name = ROOT / m.group(1), m.group(2)
        assert path.is_file(), row
        assert re.search(rf"^def {name}\(", path.read_text(), re.M), f"{row}: no test {name} in {path}"
        named.add((m.group(1), name))
    mine = {n for n in re.findall(r"^def (test_\w+)\(", Path(__file__).read_text(), re.M) if n != "test_errors_table_names_these_tests"}
    missing = mine - {n for p, n in named if p.endswith(Path(__file__).name)}
    assert not missing, f"tests of {Path(__file__).name} without a row in docs/errors.md: {sorted(missing)}"
