# SPDX-License-Identifier: MIT
"""Bad input through the real command line (a subprocess): one ``error:`` line, exit status 2, no
traceback, nothing half-written; and stdout that carries only the command's document."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.models.wm_config import preset


def subprocess_dreamwarp(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """The real command line in a fresh process (for what only a process shows: stdout's file descriptor)."""
    env = {**os.environ, "CI": "1"}
    return subprocess.run([sys.executable, "-m", "dreamwarp.cli", *args], check=False, capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env=env)


@pytest.fixture
def dreamwarp(capsys):
    """``dreamwarp(*argv)`` runs the CLI's ``main`` in this process (seconds faster than a subprocess) and
    returns a CompletedProcess-like result with its exit status and captured stdout / stderr."""

    def run(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        try:
            code = main(list(args))
        except SystemExit as e:  # argparse usage errors
            code = e.code if isinstance(e.code, int) else 2
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(list(args), code, out, err)

    return run


def assert_user_error(proc: subprocess.CompletedProcess, *needles: str, code: int = 2) -> str:
    """Exit ``code``, no traceback, the last stderr line is ``error: ...`` holding every needle; returns that line."""
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith("Warp CUDA warning")]
    assert lines and lines[-1].startswith("error:"), proc.stderr
    for n in needles:
        assert n in lines[-1], (n, lines[-1])
    return lines[-1]


@pytest.fixture(scope="module")
def clips_with_empty_file(tmp_path_factory, omomo_dir) -> Path:
    d = tmp_path_factory.mktemp("clips")
    (d / "sub8_largebox_000.pt").write_bytes((omomo_dir / "sub8_largebox_000.pt").read_bytes())
    (d / "sub8_largebox_001.pt").write_bytes(b"")
    return d


@pytest.fixture(scope="module")
def wm_run(tmp_path_factory) -> Path:
    """A folder laid out as a train-wm run (config.json of a world model + checkpoint.pt)."""
    d = tmp_path_factory.mktemp("wm_run")
    preset("tiny").to_json(d / "config.json")
    torch.save({"trainer": {}, "step": 0}, d / "checkpoint.pt")
    return d


# ------------------------------------------------------------------ devices and numbers
@pytest.mark.parametrize("value", ["nonsense", "cuda:0", "cuda:99"])
def test_bad_device_is_one_line(value, dreamwarp):
    if value == "cuda:0" and torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    proc = dreamwarp("bench", "sim", "--device", value, "--worlds", "1")
    assert_user_error(proc, "--device", repr(value))


@pytest.mark.parametrize("argv, flag", [
    (["eval", "x.pt", "--repeats", "0"], "--repeats"),
    (["eval", "x.pt", "--mass-scale", "-2"], "--mass-scale"),
    (["train-wm", "--rollouts", "r", "--out", "o", "--steps", "0"], "--steps"),
    (["bench", "env", "--num-envs", "0"], "--num-envs"),
    (["record-rollouts", "--out", "o", "--steps", "ten"], "--steps"),
])
def test_bad_numbers_are_usage_errors(argv, flag, dreamwarp):
    assert_user_error(dreamwarp(*argv), flag)


# ------------------------------------------------------------------ clips
def test_empty_clip_file_is_named_by_every_clip_command(clips_with_empty_file, tmp_path, dreamwarp):
    bad = clips_with_empty_file / "sub8_largebox_001.pt"
    check = dreamwarp("data", "check", str(clips_with_empty_file))
    assert check.returncode == 1 and "Traceback" not in check.stderr
    assert f"{bad}: unreadable or truncated file" in check.stdout
    one = dreamwarp("data", "check", str(bad))  # one bad file: the report says why
    assert one.returncode == 1 and "empty file" in one.stdout, one.stdout
    out = tmp_path / "r.rrd"
    assert_user_error(dreamwarp("replay", str(clips_with_empty_file), "--out", str(out)), str(bad))
    assert not out.exists()
    assert_user_error(dreamwarp("humanoid", "fk-error", str(clips_with_empty_file)), str(bad))
    skip = dreamwarp("replay", str(clips_with_empty_file), "--skip-invalid", "--out", str(out), "--max-clips", "1")
    assert skip.returncode == 0, skip.stderr
    assert out.is_file() and not list(tmp_path.glob(".*partial*"))


def test_missing_data_path(tmp_path, dreamwarp):
    assert_user_error(dreamwarp("replay", str(tmp_path / "nope"), "--out", str(tmp_path / "a.rrd")), "nope")
    assert not (tmp_path / "a.rrd").exists()


# ------------------------------------------------------------------ output paths
def test_out_that_cannot_be_written(tmp_path, dreamwarp):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    assert_user_error(dreamwarp("replay", "--out", str(tmp_path)), "is a folder")
    assert_user_error(dreamwarp("replay", "--out", str(a_file / "x.rrd")), "is a file")
    assert_user_error(dreamwarp("replay", "--out", str(tmp_path / "x.txt")), ".rrd")
    assert_user_error(dreamwarp("scene", "author", "--object", "box", "--out", str(tmp_path)), "is a folder")
    assert_user_error(dreamwarp("scene", "humanoid", "--out", str(a_file / "h.usda")), "is a file")
    assert_user_error(dreamwarp("data", "synth", "--out", str(a_file)), "is a file")
    assert_user_error(dreamwarp("train-wm", "--rollouts", str(tmp_path), "--out", str(a_file)), "is a file")
    assert a_file.read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]  # nothing half-written


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root can write into read-only folders")
def test_out_in_read_only_folder(tmp_path, dreamwarp):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert_user_error(dreamwarp("data", "synth", "--out", str(ro / "clips")), "not writable")
        assert_user_error(dreamwarp("replay", "--out", str(ro / "r.rrd")), "not writable")
    finally:
        ro.chmod(0o700)


def test_scene_author_writes_atomically(tmp_path, dreamwarp):
    out = tmp_path / "scene.usda"
    proc = dreamwarp("scene", "author", "--object", "box", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().startswith("#usda")
    again = dreamwarp("scene", "author", "--object", "box", "--out", str(out))  # an existing output file is replaced
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.usda"]
    assert_user_error(dreamwarp("scene", "check", str(tmp_path / "missing.usda")), "missing.usda", "no such file")


# ------------------------------------------------------------------ checkpoints and run folders
def test_world_model_run_given_as_policy_checkpoint(wm_run, tmp_path, dreamwarp):
    for target in (wm_run, wm_run / "checkpoint.pt"):
        assert_user_error(dreamwarp("eval", str(target)), "world-model run")
        assert_user_error(dreamwarp("record-rollouts", str(target), "--out", str(tmp_path / "r"), "--steps", "2"),
                          "world-model run")
    assert not (tmp_path / "r").exists()


def test_malformed_config_and_empty_run_folder(tmp_path, dreamwarp):
    run = tmp_path / "run"
    run.mkdir()
    assert_user_error(dreamwarp("eval", str(run)), "holds no model_")
    (run / "model_000001.pt").write_bytes(b"")
    (run / "config.json").write_text("{not json")
    assert_user_error(dreamwarp("eval", str(run)), str(run / "config.json"), "malformed JSON")
    (run / "config.json").unlink()
    assert_user_error(dreamwarp("eval", str(run / "model_000001.pt")), "config.json")


def test_world_model_commands(tmp_path, wm_run, dreamwarp):
    assert_user_error(dreamwarp("train-wm", "--rollouts", str(tmp_path / "none"), "--out", str(tmp_path / "o")), "--rollouts", "none")
    (tmp_path / "notrollouts").mkdir()
    assert_user_error(dreamwarp("train-wm", "--rollouts", str(tmp_path / "notrollouts"), "--out", str(tmp_path / "o")),
                      "not a rollout directory")
    assert not (tmp_path / "o").exists()
    assert_user_error(dreamwarp("eval-wm", "--checkpoint", str(tmp_path / "nowm"), "--rollouts", str(tmp_path)), "nowm")
    assert_user_error(dreamwarp("eval-wm", "--checkpoint", str(wm_run), "--rollouts", str(tmp_path / "notrollouts")),
                      "not a rollout directory")


# ------------------------------------------------------------------ stdout is the document
@pytest.mark.slow
def test_json_stdout_is_only_the_document(tmp_path):
    """Warp's banner and module-load lines (it compiles kernels here) go to stderr, not stdout."""
    proc = subprocess_dreamwarp("bench", "render", "--device", "cpu", "--worlds", "1", "--repeats", "1", "--no-sensor", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert isinstance(doc, dict)
    verbose = subprocess_dreamwarp("-v", "data", "check", "--json")
    assert json.loads(verbose.stdout)["valid"] is True
    bad = subprocess_dreamwarp("eval", str(tmp_path / "missing.pt"))  # the error path of a real process
    assert_user_error(bad, "missing.pt")
    assert bad.stdout == ""
