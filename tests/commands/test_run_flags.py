# SPDX-License-Identifier: MIT
"""The resumable training verbs' shared flags (``_config_flags.add_run_flags`` / ``run_config_from_args``): the loop
flags, ``--resume`` naming what a resume may change, ``--overwrite``; a fresh run is the preset with the given
settings, a resume the saved run's with only the resumable ones changed."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from typing import Any

import pytest

from dreamwarp.commands._config_flags import (
    OVERWRITE_HELP,
    Flag,
    add_overwrite_flag,
    add_run_flags,
    run_config_from_args,
    run_flags,
    size_flags,
    task_flags,
)
from dreamwarp.config_io import save_config_json
from dreamwarp.learn.runners.run_settings import ResumeConflictError

NAMES = {"time_limit_s": "--time-limit", "save_every_s": "--save-every", "net.width": "--width"}


@dataclass
class Net:
    width: int = 8


@dataclass
class ToyRun:
    preset: str = "small"
    data: str | None = None
    iterations: int = 10
    device: str = "cpu"
    seed: int = 0
    segments: str = "whole"
    time_limit_s: float | None = None
    save_interval: int = 5
    save_every_s: float | None = None
    net: Net = field(default_factory=Net)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> ToyRun:
        base = cls(preset=name, iterations={"small": 10, "big": 1000}[name])
        return dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    p.add_argument("--out", required=True)
    add_run_flags(p, ToyRun, ["preset", "data", "iterations", "device", "seed", "net.width", *run_flags()],
                  names=NAMES, resumable=("iterations", "device", "time_limit_s"))
    return p


def _config(argv: list[str]) -> ToyRun:
    return run_config_from_args(_parser().parse_args(argv), ToyRun, "small", names=NAMES, path_fields=("data",),
                                resumable=("iterations", "device", "time_limit_s"))


def test_the_run_flags_resume_and_overwrite_are_registered():
    p = _parser()
    dests = {s: a.dest for a in p._actions for s in a.option_strings}
    assert {k: dests[k] for k in ("--segments", "--time-limit", "--save-interval", "--save-every", "--resume",
                                  "--overwrite", "--width")} == {
        "--segments": "segments", "--time-limit": "time_limit_s", "--save-interval": "save_interval",
        "--save-every": "save_every_s", "--resume": "resume", "--overwrite": "overwrite", "--width": "width"}
    helps = {a.dest: a.help for a in p._actions}
    assert helps["resume"].endswith("(only --iterations, --device, --time-limit may change)")
    assert helps["overwrite"] == OVERWRITE_HELP + " and start a new one"
    assert helps["save_every_s"].endswith("(default: 600 for gpu-1k)")
    args = p.parse_args(["--out", "o"])
    assert (args.resume, args.overwrite, args.segments, args.time_limit_s) == (False, False, None, None)
    with pytest.raises(SystemExit):
        p.parse_args(["--out", "o", "--segments", "some"])  # not a segment mode
    custom = {f.field: f.help for f in run_flags(segments="S", save_every="never")}
    assert custom["segments"] == "S" and custom["save_every_s"].endswith("(default: never)")
    q = argparse.ArgumentParser()
    add_overwrite_flag(q)
    assert q.parse_args(["--overwrite"]).overwrite and q._actions[-1].help == OVERWRITE_HELP


def test_a_fresh_run_is_the_preset_with_the_given_settings(tmp_path):
    out = str(tmp_path / "run")
    assert _config(["--out", out]) == ToyRun.from_preset("small")
    cfg = _config(["--out", out, "--preset", "big", "--seed", "3", "--width", "16", "--segments", "still"])
    assert cfg == dataclasses.replace(ToyRun.from_preset("big"), seed=3, segments="still", net=Net(width=16))


def test_a_resume_keeps_the_saved_run_and_changes_only_resumable_settings(tmp_path):
    out = tmp_path / "run"
    saved = dataclasses.replace(ToyRun.from_preset("big"), seed=4, data=str(tmp_path / "clips"))
    save_config_json(out / "config.json", saved)
    (out / "model_000001.pt").write_bytes(b"")  # a checkpoint to resume from (only its name is checked here)
    cfg = _config(["--out", str(out), "--resume", "--iterations", "2000", "--time-limit", "60"])
    assert cfg == dataclasses.replace(saved, iterations=2000, time_limit_s=60.0)
    same = _config(["--out", str(out), "--resume", "--seed", "4", "--preset", "big"])  # the run's own values: fine
    assert same == saved
    with pytest.raises(ResumeConflictError, match=r"cannot change --seed 5 \(the run has 4\); --width 3 \(the run has 8\)"):
        _config(["--out", str(out), "--resume", "--seed", "5", "--width", "3"])


def test_given_settings_and_another_preset_function_are_honoured(tmp_path):
    calls = []

    def preset(name: str, **top: Any) -> ToyRun:
        calls.append((name, top))
        return ToyRun.from_preset("small", **top)

    args = _parser().parse_args(["--out", str(tmp_path), "--preset", "big", "--seed", "1"])
    cfg = run_config_from_args(args, ToyRun, "small", names=NAMES, path_fields=(), given={"seed": 9, "net.width": 2},
                               from_preset=preset)
    assert calls == [("small", {"seed": 9})] and cfg.net.width == 2 and cfg.seed == 9


def test_flag_groups_keep_their_order_and_fields():
    assert [f.field for f in run_flags()] == ["segments", "time_limit_s", "save_interval", "save_every_s"]
    assert [f.field for f in task_flags()] == ["data", "assets", "scene", "object_name", "subjects"]
    assert [f.field for f in size_flags()] == ["device", "num_envs", "iterations", "seed"]
    assert all(isinstance(f, Flag) for f in run_flags() + task_flags() + size_flags())
    p = argparse.ArgumentParser()
    add_run_flags(p, ToyRun, [task_flags()[0], size_flags()[0]], names={}, resumable=())
    args = p.parse_args(["--data", "clips"])
    assert args.device == "cpu" and args.data.endswith("/clips") and args.data.startswith("/")  # absolute


def test_exit_status_of_a_training_verb(capsys):
    import signal
    from types import SimpleNamespace

    from dreamwarp.commands.train_teacher import exit_status, finished, stopped
    from dreamwarp.learn.runners.on_policy import NonFiniteError

    def fail(e: Exception):
        def start():
            raise e
        return start

    assert exit_status(fail(NonFiniteError("reward term x is nan")), finished) == 1
    assert exit_status(fail(FileExistsError("run exists")), finished) == 2
    assert capsys.readouterr().err.splitlines() == ["error: reward term x is nan", "error: run exists"]
    done = SimpleNamespace(interrupted=None, iteration=4, last_saved=None, history=[{"reward": 0.5, "n": 3}])
    assert exit_status(lambda: done, finished) == 0 and stopped(done) is None
    assert "trained to iteration 4; last: reward=0.5" in capsys.readouterr().out
    cut = SimpleNamespace(interrupted="SIGTERM", iteration=3, last_saved="R/model_000003.pt", history=[])
    assert finished(cut) == 128 + int(signal.SIGTERM)
    assert capsys.readouterr().err.strip() == "SIGTERM: stopped after iteration 3; saved R/model_000003.pt; continue with --resume"
    assert stopped(SimpleNamespace(**{**vars(cut), "last_saved": None})) == 128 + int(signal.SIGTERM)
    assert capsys.readouterr().err.strip() == "SIGTERM: stopped after iteration 3"
