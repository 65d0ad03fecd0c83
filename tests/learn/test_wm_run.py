# SPDX-License-Identifier: MIT
"""The world-model run as a library function, with the teacher runs' guarantees: a format-1 checkpoint
written atomically and CRC-checked on reading (a corrupt one is an error naming it, nothing half-read), an
existing run refused or moved aside, config.json read strictly, metrics through the shared sink, and
checkpoints written before the format entry still loading."""

from __future__ import annotations

import json

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.config_io import ConfigError
from dreamwarp.learn.rollouts.synthetic import write_synthetic_rollouts
from dreamwarp.learn.runners import checkpoint as ck
from dreamwarp.learn.runners.metrics_sink import read_metrics
from dreamwarp.learn.world_model.run import (
    WorldModelRunConfig,
    load_world_model,
    train_world_model,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory):
    return write_synthetic_rollouts(tmp_path_factory.mktemp("roll") / "r", steps=12, num_envs=3, prop_dim=12, action_dim=4,
                                    image_shape=(2, 16, 16), ig_dim=6, episode_len=10)


def _cfg(rollouts, **kw) -> WorldModelRunConfig:
    return WorldModelRunConfig(rollouts=str(rollouts), **{"preset": "tiny", "steps": 2, "log_every": 1, **kw})


def test_run_files_checkpoint_and_metrics(rollouts, tmp_path):
    out = tmp_path / "run"
    res = train_world_model(_cfg(rollouts, holdout_envs=1), out)
    assert res.step == 2 and res.eval is not None and res.eval["envs"] == [2, 3]
    state = ck.load_checkpoint(out / "checkpoint.pt")  # verified, format 1
    assert state["format"] == ck.CHECKPOINT_FORMAT and state["step"] == 2 and set(state["rng"]) >= {"python", "numpy", "torch"}
    assert state["config"] == json.loads((out / "config.json").read_text())
    run = json.loads((out / "run.json").read_text())
    assert run["preset"] == "tiny" and run["holdout_envs"] == 1 and run["out"] == str(out)
    lines = read_metrics(out)
    assert [m["step"] for m in lines] == [1, 2] and all("kl_dyn" in m and "seq_steps_per_s" in m for m in lines)
    assert any(p.name.startswith("events.out.tfevents") for p in out.iterdir())
    assert not any(p.name.endswith(".tmp") for p in out.iterdir())
    model, ckpt = load_world_model(out)
    assert ckpt["step"] == 2
    for k, v in res.model.state_dict().items():
        assert torch.equal(v.cpu(), model.state_dict()[k]), k


def test_existing_run_is_refused_or_moved_aside(rollouts, tmp_path):
    out = tmp_path / "run"
    train_world_model(_cfg(rollouts, steps=1), out)
    before = (out / "checkpoint.pt").read_bytes()
    with pytest.raises(ck.RunExistsError, match="already holds a run .*--resume.*--overwrite"):
        train_world_model(_cfg(rollouts, steps=1), out)
    assert (out / "checkpoint.pt").read_bytes() == before
    train_world_model(_cfg(rollouts, steps=1, seed=4), out, overwrite=True)
    old = [p for p in tmp_path.iterdir() if p.name.startswith("run.old-")]
    assert len(old) == 1 and (old[0] / "checkpoint.pt").read_bytes() == before
    assert ck.load_checkpoint(out / "checkpoint.pt")["run"]["seed"] == 4
    with pytest.raises(ck.NoCheckpointError, match=r"--resume: .*nothing has no checkpoint.pt to resume from \(no such folder\)"):
        train_world_model(_cfg(rollouts), tmp_path / "nothing", resume=True)
    assert not (tmp_path / "nothing").exists()


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_corrupt_checkpoint_is_named_on_resume_and_eval(rollouts, tmp_path, capsys, damage):
    out = tmp_path / "run"
    train_world_model(_cfg(rollouts, steps=1), out)
    path = out / "checkpoint.pt"
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:  # inside a tensor's bytes: torch.load alone would read it without complaint
        data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ck.CheckpointError, match=f"{path}: (truncated|corrupt)"):
        train_world_model(_cfg(rollouts, steps=2), out, resume=True)
    with pytest.raises(ck.CheckpointError, match=f"{path}: (truncated|corrupt)"):
        load_world_model(out)
    capsys.readouterr()
    assert main(["train-wm", "--rollouts", str(rollouts), "--out", str(out), "--steps", "2", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: ") and "Traceback" not in err[0]


def test_config_json_is_read_strictly(rollouts, tmp_path):
    out = tmp_path / "run"
    train_world_model(_cfg(rollouts, steps=1), out)
    cfg = json.loads((out / "config.json").read_text())
    cfg["rssm"]["detre"] = 3
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ConfigError, match=f"{out / 'config.json'}: unknown key rssm.detre"):
        train_world_model(_cfg(rollouts, steps=2), out, resume=True)
    with pytest.raises(ConfigError, match="unknown key rssm.detre"):
        load_world_model(out / "checkpoint.pt")


def test_checkpoint_without_format_entry_still_resumes(rollouts, tmp_path):
    """A checkpoint.pt of the layout before format 1 (plain torch.save, torch CPU RNG only) resumes to the same
    weights as a run that was never interrupted."""
    straight = train_world_model(_cfg(rollouts, steps=3), tmp_path / "straight")
    part = tmp_path / "part"
    train_world_model(_cfg(rollouts, steps=2), part)
    state = ck.load_checkpoint(part / "checkpoint.pt")
    old = {k: v for k, v in state.items() if k != "format"} | {"rng": {"torch": state["rng"]["torch"]}}
    torch.save(old, part / "checkpoint.pt")
    resumed = train_world_model(_cfg(rollouts, steps=3), part, resume=True)
    assert resumed.step == 3
    for k, v in straight.model.state_dict().items():
        assert torch.equal(v, resumed.model.state_dict()[k]), k
