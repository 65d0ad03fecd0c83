# SPDX-License-Identifier: MIT
"""Command-line flags derived from the run-config dataclasses: types, choices, lists, booleans and help come
from the dataclass; bad values are one usage line; the three training verbs keep every flag name, dest and
meaning they had, map onto their configs, and import the simulator only when they run."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
from dataclasses import dataclass, field
from typing import Literal

import pytest

from dreamwarp import cli
from dreamwarp.commands._config_flags import (
    Flag,
    add_config_flags,
    defer_flags,
    flag_name,
    overrides_from_args,
)


@dataclass(frozen=True)
class Net:
    width: int = 8  # hidden units
    gain: float | None = None


@dataclass(frozen=True)
class Toy:
    steps: int = 10  # how many steps
    rate: float = 0.5
    name: str | None = None
    fast: bool = False  # go fast
    mode: Literal["a", "b"] = "a"
    tags: list[str] | None = None
    note: str = field(default="", metadata={"help": "a note from the metadata"})
    net: Net = field(default_factory=Net)


def _parser(**kw) -> argparse.ArgumentParser:
    p = cli._Parser(prog="dreamwarp toy")  # one-line usage errors, as every verb's parser
    add_config_flags(p, Toy, ["steps", "rate", "name", "fast", "mode", Flag("tags", name="--tag"), "note",
                              Flag("net.width", name="--width"), Flag("net.gain", help="the gain")], **kw)
    return p


def test_types_choices_lists_and_help_come_from_the_dataclass():
    p = _parser()
    args = p.parse_args(["--steps", "3", "--rate", "2", "--fast", "--mode", "b", "--tag", "x", "--tag", "y",
                         "--width", "16", "--gain", "0.1"])
    assert overrides_from_args(args) == {"steps": 3, "rate": 2.0, "fast": True, "mode": "b", "tags": ["x", "y"],
                                         "net.width": 16, "net.gain": 0.1}
    assert (args.steps, args.width, args.gain, args.tags) == (3, 16, 0.1, ["x", "y"])  # dests: field, or the flag for nested
    assert overrides_from_args(p.parse_args([])) == {}  # nothing given: nothing overridden
    assert overrides_from_args(p.parse_args(["--no-fast"])) == {"fast": False}
    helps = {a.option_strings[0]: a.help for a in p._actions if a.option_strings}
    assert helps["--steps"] == "how many steps" and helps["--fast"] == "go fast" and helps["--width"] == "hidden units"
    assert helps["--note"] == "a note from the metadata" and helps["--gain"] == "the gain"
    with_defaults = _parser(field_defaults=True)
    assert overrides_from_args(with_defaults.parse_args([]))["steps"] == 10
    assert "(default: 10)" in with_defaults.format_help()
    assert flag_name("ppo.learning_rate") == "--learning-rate" and flag_name("object_name", {"object_name": "--object"}) == "--object"
    with pytest.raises(KeyError, match="no field 'stpes'"):
        add_config_flags(argparse.ArgumentParser(), Toy, ["stpes"])


@pytest.mark.parametrize("argv, needle", [
    (["--steps", "ten"], "--steps: 'ten' is not an integer"),
    (["--rate", "nan"], "--rate: 'nan': expected a finite number"),
    (["--mode", "c"], "--mode: invalid choice: 'c'"),
    (["--width", "1.5"], "--width: '1.5' is not an integer"),
])
def test_bad_values_are_one_usage_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as e:
        _parser().parse_args(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and err[0].startswith("error: dreamwarp toy: argument ") and needle in err[0]


def test_deferred_flags_are_added_once_when_the_parser_is_used():
    calls = []
    p = argparse.ArgumentParser(prog="x")
    defer_flags(p, lambda q: (calls.append(1), add_config_flags(q, Toy, ["steps"])))
    assert calls == [] and not any("--steps" in a.option_strings for a in p._actions)
    assert overrides_from_args(p.parse_args(["--steps", "4"])) == {"steps": 4}
    assert "--steps" in p.format_help() and calls == [1]


# ------------------------------------------------------------------ the training verbs
_TEACHER_FLAGS = {  # every flag train-teacher had before the helper, with its dest
    "--out": "out", "--data": "data", "--assets": "assets", "--object": "object_name", "--subject": "subjects",
    "--preset": "preset", "--device": "device", "--num-envs": "num_envs", "--iterations": "iterations", "--seed": "seed",
    "--solver": "solver", "--mass-scale": "object_mass_scale", "--compile": "compile", "--no-compile": "compile", "--lr": "lr",
    "--actor-output-gain": "actor_output_gain", "--action-mode": "action_mode", "--residual-scale": "residual_scale",
    "--segments": "segments", "--time-limit": "time_limit_s", "--save-interval": "save_interval", "--save-every": "save_every_s",
    "--resume": "resume", "--overwrite": "overwrite",
}
_GENERALIST_FLAGS = {"--teacher": "teachers", "--out": "out", "--iterations": "iterations", "--device": "device",
                     "--num-envs": "num_envs", "--schedule": "schedule", "--beta-start": "beta_start", "--beta-decay": "beta_decay",
                     "--save-interval": "save_interval", "--lr": "lr", "--overwrite": "overwrite"}
_WM_FLAGS = {"--rollouts": "rollouts", "--preset": "preset", "--out": "out", "--device": "device", "--steps": "steps",
             "--resume": "resume", "--seed": "seed", "--holdout-envs": "holdout_envs", "--save-every": "save_every",
             "--log-every": "log_every", "--lr": "lr", "--compile": "compile", "--threads": "threads", "--overwrite": "overwrite"}


def _verb(name: str) -> argparse.ArgumentParser:
    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    p = sub.choices[name]
    p.format_help()  # deferred flags are added
    return p


@pytest.mark.parametrize("verb, flags", [("train-teacher", _TEACHER_FLAGS), ("train-generalist", _GENERALIST_FLAGS),
                                         ("train-wm", _WM_FLAGS)])
def test_every_flag_keeps_its_name_and_dest(verb, flags):
    p = _verb(verb)
    have = {s: a.dest for a in p._actions for s in a.option_strings if s.startswith("--") and s != "--help"}
    assert {k: have.get(k) for k in flags} == flags
    extra = set(have) - set(flags)
    # --scene: a user's USD stage, --robot: the G1, --init-from: a teacher continued from a continuation export,
    # --graph-step: the whole env step in one CUDA graph
    assert extra <= {"--no-compile", "--overwrite", "--scene", "--robot", "--init-from", "--graph-step"}, extra


def test_train_teacher_flags_reach_the_config(tmp_path):
    from dreamwarp.commands.train_teacher import run_config
    from dreamwarp.learn.runners.teacher import TeacherRunConfig

    p = cli.build_parser()
    args = p.parse_args(["train-teacher", "--out", str(tmp_path / "r"), "--preset", "gpu-1k", "--object", "largebox",
                         "--subject", "sub2", "--subject", "sub3", "--data", "clips", "--num-envs", "64", "--lr", "1e-4",
                         "--actor-output-gain", "0.01", "--no-compile", "--time-limit", "0", "--mass-scale", "5",
                         "--segments", "still", "--save-every", "30"])
    cfg = run_config(args)
    expected = dataclasses.replace(TeacherRunConfig.from_preset("gpu-1k"), object_name="largebox", subjects=["sub2", "sub3"],
                                   data=str((tmp_path.cwd() / "clips").absolute()), num_envs=64, compile=False, time_limit_s=0.0,
                                   object_mass_scale=5.0, segments="still", save_every_s=30.0)
    expected = dataclasses.replace(expected, ppo=dataclasses.replace(expected.ppo, learning_rate=1e-4),
                                   network=dataclasses.replace(expected.network, actor_output_gain=0.01))
    assert cfg == expected
    plain = run_config(p.parse_args(["train-teacher", "--out", str(tmp_path / "r")]))
    assert plain == TeacherRunConfig.from_preset("tiny")


@pytest.mark.parametrize("argv, flag", [
    (["train-teacher", "--out", "o", "--num-envs", "0"], "--num-envs"),
    (["train-teacher", "--out", "o", "--lr", "-1"], "--lr"),
    (["train-teacher", "--out", "o", "--device", "nonsense"], "--device"),
    (["train-teacher", "--out", "o", "--action-mode", "relative"], "--action-mode"),
    (["train-generalist", "--teacher", "a.pt", "--out", "o", "--iterations", "0"], "--iterations"),
    (["train-generalist", "--teacher", "a.pt", "--out", "o", "--iterations", "1", "--beta-start", "-1"], "--beta-start"),
    (["train-wm", "--rollouts", "r", "--out", "o", "--holdout-envs", "-1"], "--holdout-envs"),
])
def test_bad_values_of_the_training_verbs(argv, flag, capsys):
    with pytest.raises(SystemExit) as e:
        cli.build_parser().parse_args(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and f"argument {flag}" in err[0], err


def test_generalist_and_world_model_defaults():
    from dreamwarp.learn.algorithms.distillation import DistillationConfig
    from dreamwarp.learn.runners.teacher import TeacherRunConfig
    from dreamwarp.learn.world_model.run import WorldModelRunConfig

    args = cli.build_parser().parse_args(["train-generalist", "--teacher", "a.pt", "--out", "o", "--iterations", "3"])
    assert overrides_from_args(args, DistillationConfig) == {"schedule": "dagger", "beta_start": 500, "beta_decay": 5000}
    assert overrides_from_args(args, TeacherRunConfig) == {"iterations": 3, "device": "cpu", "save_interval": 500}
    args = cli.build_parser().parse_args(["train-wm", "--rollouts", "r", "--out", "o", "--lr", "3e-4", "--compile"])
    assert WorldModelRunConfig(**overrides_from_args(args, WorldModelRunConfig)) == WorldModelRunConfig(rollouts="r", lr=3e-4,
                                                                                                         compile=True)


def test_the_command_line_does_not_import_the_simulator():
    code = ("import sys; from dreamwarp import cli; cli.build_parser(); "
            "print(any(m in sys.modules for m in ('newton', 'dreamwarp.learn.runners.teacher')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stderr[-2000:]
