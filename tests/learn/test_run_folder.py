# SPDX-License-Identifier: MIT
"""No silent data loss in run folders: a folder holding a run is refused or moved aside, ``--resume``
needs a checkpoint and the run's own settings, a corrupt newest checkpoint falls back to the newest
good one, stale ``.tmp`` files are removed, and a checkpoint whose config.json belongs to another run
is an error naming both files."""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the toy env lives beside the tests (import-mode=importlib)
from point_mass_env import PointMassEnv  # noqa: E402

from dreamwarp.cli import main  # noqa: E402
from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig  # noqa: E402
from dreamwarp.learn.runners import checkpoint as ck  # noqa: E402
from dreamwarp.learn.runners.on_policy import (  # noqa: E402
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.learn.runners.teacher import (  # noqa: E402
    TeacherRunConfig,
    load_teacher,
    make_policy,
    resume_config,
)
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig  # noqa: E402

NET = ActorCriticConfig(actor_hidden=(16,), critic_hidden=(16,))


def _fake_run(folder: Path, iterations=(1,), **cfg_overrides) -> TeacherRunConfig:
    """A teacher run folder as train-teacher leaves it (config.json + checkpoints with their config), without training."""
    cfg = TeacherRunConfig.from_preset("tiny", object_name="box", **cfg_overrides)
    policy = make_policy(cfg)
    ck.save_config(folder, cfg)
    for it in iterations:
        ck.save_checkpoint(ck.checkpoint_path(folder, it), {"iteration": it, "algorithm": {"policy": policy.state_dict()},
                                                            "config": ck.config_to_dict(cfg)})
    return cfg


# ------------------------------------------------------------------ the folder
def test_a_folder_holding_a_run_is_refused_or_moved_aside(tmp_path, caplog):
    run = tmp_path / "run"
    _fake_run(run, (1, 2))
    (run / "notes.txt").write_text("mine")
    with pytest.raises(ck.RunExistsError, match=f"{run} already holds a run .*config.json.*--resume.*--overwrite"):
        ck.prepare_run_folder(run)
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "model_000001.pt", "model_000002.pt", "notes.txt"]
    with caplog.at_level(logging.WARNING, logger="dreamwarp.learn.runners.checkpoint"):
        moved = ck.prepare_run_folder(run, overwrite=True)
    assert moved.parent == tmp_path and moved.name.startswith("run.old-") and moved.name.endswith("Z")
    assert sorted(p.name for p in moved.iterdir()) == ["config.json", "model_000001.pt", "model_000002.pt", "notes.txt"]
    assert run.is_dir() and not any(run.iterdir()) and str(moved) in caplog.text
    # a second overwrite within the same second gets its own name
    _fake_run(run)
    again = ck.prepare_run_folder(run, overwrite=True)
    assert again != moved and again.is_dir() and moved.is_dir()
    # files that are not a run (an eval output, notes) do not make a folder a run
    (run / "notes.txt").write_text("x")
    assert ck.prepare_run_folder(run) is None
    with pytest.raises(ck.RunExistsError, match="is a file"):
        ck.prepare_run_folder(run / "notes.txt")
    with pytest.raises(ValueError, match="one of them"):
        ck.prepare_run_folder(run, resume=True, overwrite=True)


def test_resume_needs_a_checkpoint_and_stale_tmp_files_go(tmp_path):
    with pytest.raises(ck.NoCheckpointError, match=r"--resume: .*typo has no model_\*\.pt checkpoint .*no such folder"):
        ck.prepare_run_folder(tmp_path / "typo", resume=True)
    assert not (tmp_path / "typo").exists()  # a typo creates nothing
    run = tmp_path / "run"
    run.mkdir()
    ck.save_config(run, {"a": 1})
    with pytest.raises(ck.NoCheckpointError, match="it holds config.json"):
        ck.prepare_run_folder(run, resume=True)
    ck.save_checkpoint(ck.checkpoint_path(run, 3), {"iteration": 3})
    (run / "model_000004.pt.tmp").write_bytes(b"half a checkpoint")  # a save that a kill interrupted
    (run / "config.json.tmp").write_bytes(b"{")
    assert ck.prepare_run_folder(run, resume=True) is None
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "model_000003.pt"]


def test_cli_refuses_a_second_run_and_a_resume_without_checkpoint(tmp_path, capsys):
    run = tmp_path / "run"
    _fake_run(run)
    before = (run / "model_000001.pt").read_bytes()
    assert main(["train-teacher", "--object", "box", "--out", str(run), "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--overwrite" in err and len(err.strip().splitlines()) == 1
    assert (run / "model_000001.pt").read_bytes() == before
    assert main(["train-teacher", "--out", str(tmp_path / "tpyo"), "--resume"]) == 2
    assert "has no model_*.pt checkpoint to resume from" in capsys.readouterr().err
    assert not (tmp_path / "tpyo").exists()


def test_resume_refuses_flags_it_cannot_honour(tmp_path, capsys):
    run = tmp_path / "run"
    cfg = _fake_run(run, num_envs=3)
    # resumable settings are taken; the same value of any other is fine; a different one is refused by its flag
    again = resume_config(run, {"iterations": 99, "device": "cpu", "num_envs": 3, "ppo.learning_rate": cfg.ppo.learning_rate})
    assert again.iterations == 99 and again.num_envs == 3 and dataclasses.replace(again, iterations=cfg.iterations) == cfg
    with pytest.raises(ValueError, match=r"cannot change --lr 0\.001 \(the run has 0\.0003\); --num-envs 8 \(the run has 3\)"):
        resume_config(run, {"ppo.learning_rate": 1e-3, "num_envs": 8})
    assert main(["train-teacher", "--out", str(run), "--resume", "--preset", "gpu", "--iterations", "5"]) == 2
    err = capsys.readouterr().err
    assert "--preset 'gpu' (the run has 'tiny')" in err and "drop that flag" in err
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "model_000001.pt"]  # nothing written


# ------------------------------------------------------------------ corrupt checkpoints
def _runner(log_dir: Path | None) -> OnPolicyRunner:
    seed_everything(0)
    ppo = PPO(ActorCritic(6, 2, NET), PPOConfig(horizon=8, minibatch_size=64, mini_epochs=1), 8)
    return OnPolicyRunner(PointMassEnv(8), ppo, RunnerConfig(save_interval=1, progress_bar=False, tensorboard=False), log_dir=log_dir)


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty"])
def test_resume_falls_back_from_a_corrupt_newest_checkpoint(tmp_path, damage, caplog):
    run = tmp_path / "run"
    _runner(run).learn(3)
    newest = run / "model_000003.pt"
    data = bytearray(newest.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":  # inside a tensor's bytes: torch.load alone would read it without complaint
        data[len(data) // 2] ^= 0xFF
    else:
        data = bytearray()
    newest.write_bytes(bytes(data))
    with pytest.raises(ck.CheckpointError, match=f"{newest}: (truncated|corrupt)"):
        ck.load_checkpoint(newest)
    resumed = _runner(None)
    with caplog.at_level(logging.WARNING):
        assert resumed.resume(run) == run / "model_000002.pt"
    assert resumed.iteration == 2
    assert "model_000003.pt" in caplog.text and "model_000002.pt" in caplog.text
    assert (run / "model_000003.pt.corrupt").is_file() and not newest.exists()  # kept for inspection, out of the way
    straight = _runner(None)
    straight.learn(2)
    for k, v in straight.alg.policy.state_dict().items():
        assert torch.equal(v, resumed.alg.policy.state_dict()[k]), k


def test_no_readable_checkpoint_is_an_error_naming_them(tmp_path):
    for it in (1, 2):
        ck.checkpoint_path(tmp_path, it).write_bytes(b"garbage")
    with pytest.raises(ck.CheckpointError, match="no readable checkpoint .*model_000002.pt: truncated.*model_000001.pt"):
        _runner(None).resume(tmp_path)


# ------------------------------------------------------------------ checkpoint vs config.json
def test_eval_checks_the_checkpoint_against_config_json(tmp_path, capsys):
    run = tmp_path / "run"
    cfg = _fake_run(run)
    assert load_teacher(run / "model_000001.pt")[1].ppo == cfg.ppo
    # settings a resume may change do not matter; others do (the old overwrite bug: a new config.json beside old checkpoints)
    ck.save_config(run, dataclasses.replace(cfg, iterations=7, time_limit_s=60.0))
    load_teacher(run / "model_000001.pt")
    ck.save_config(run, dataclasses.replace(cfg, seed=5, ppo=dataclasses.replace(cfg.ppo, learning_rate=1e-4)))
    with pytest.raises(ck.CheckpointError, match=r"model_000001.pt was trained with other settings than .*config.json holds "
                                                  r"\(ppo.learning_rate: 0.0003 in the checkpoint, 0.0001 in config.json; seed: 0"):
        load_teacher(run / "model_000001.pt")
    assert main(["eval", str(run / "model_000001.pt"), "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err
    assert "belongs to another run" in err and "Traceback" not in err


def test_eval_names_a_corrupt_checkpoint(tmp_path, capsys):
    run = tmp_path / "run"
    _fake_run(run)
    path = run / "model_000001.pt"
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ck.CheckpointError, match="model_000001.pt: truncated or not a checkpoint"):
        load_teacher(path)
    assert main(["eval", str(path), "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err
    assert "model_000001.pt: truncated or not a checkpoint" in err and "Traceback" not in err
    # a readable checkpoint of another network
    _fake_run(run)
    other = make_policy(dataclasses.replace(TeacherRunConfig.from_preset("tiny"), network=NET))
    ck.save_checkpoint(path, {"algorithm": {"policy": other.state_dict()}})
    with pytest.raises(ck.CheckpointError, match="its policy does not fit the network of"):
        load_teacher(path)


def test_checkpoints_carry_the_config_json_of_their_run(tmp_path):
    runner = _runner(tmp_path / "r")
    runner.run_config = {"ppo": {"lr": 1.0}, "net": [4, 4]}
    runner.learn(1)
    assert ck.load_checkpoint(tmp_path / "r" / "model_000001.pt")["config"] == json.loads((tmp_path / "r" / "config.json").read_text())


def test_train_generalist_refuses_a_folder_holding_a_run_before_loading_anything(tmp_path):
    from dreamwarp.learn.runners.generalist import train_generalist

    run = tmp_path / "gen"
    _fake_run(run)
    with pytest.raises(ck.RunExistsError, match="already holds a run"):
        train_generalist([tmp_path / "nowhere" / "model_000001.pt"], run, iterations=1)  # no specialist is read
