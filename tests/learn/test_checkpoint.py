# SPDX-License-Identifier: MIT
"""Atomic checkpoint and config writing; latest-checkpoint lookup; RNG capture."""

import dataclasses
import random

import pytest
import torch

from dreamwarp.learn.runners import checkpoint as ck


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "model_000001.pt"
    ck.save_checkpoint(path, {"iteration": 1, "w": torch.ones(3)})
    assert ck.load_checkpoint(path)["iteration"] == 1

    def broken(obj, f):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(ck.torch, "save", broken)
    with pytest.raises(OSError, match="disk full"):
        ck.save_checkpoint(path, {"iteration": 2})
    monkeypatch.undo()
    assert ck.load_checkpoint(path)["iteration"] == 1  # untouched
    assert [p.name for p in tmp_path.iterdir()] == ["model_000001.pt"]  # no temp file left


def test_load_rejects_foreign_files_and_missing_paths(tmp_path):
    torch.save({"hello": 1}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a dreamwarp checkpoint"):
        ck.load_checkpoint(tmp_path / "x.pt")
    with pytest.raises(FileNotFoundError):
        ck.load_checkpoint(tmp_path / "nope.pt")


def test_config_json_and_latest(tmp_path):
    @dataclasses.dataclass
    class Inner:
        hidden: tuple = (4, 8)

    @dataclasses.dataclass
    class Outer:
        lr: float = 1e-3
        inner: Inner = dataclasses.field(default_factory=Inner)
        path: object = tmp_path

    ck.save_config(tmp_path, Outer())
    assert ck.load_config(tmp_path) == {"lr": 1e-3, "inner": {"hidden": [4, 8]}, "path": str(tmp_path)}
    with pytest.raises(TypeError, match="cannot be written as JSON"):
        ck.config_to_dict({"x": object()})
    assert ck.latest_checkpoint(tmp_path) is None
    for it in (5, 40, 7):
        ck.save_checkpoint(ck.checkpoint_path(tmp_path, it), {})
    assert ck.latest_checkpoint(tmp_path).name == "model_000040.pt"


def test_rng_state_round_trip():
    s = ck.rng_state()
    a = (random.random(), torch.rand(3))
    ck.set_rng_state(s)
    b = (random.random(), torch.rand(3))
    assert a[0] == b[0] and torch.equal(a[1], b[1])
