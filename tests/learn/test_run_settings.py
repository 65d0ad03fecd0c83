# SPDX-License-Identifier: MIT
"""The settings every run type shares (dreamwarp.learn.runners.run_settings): config.json of runs written before
the shared tables still read, a resume takes only the resumable settings, a checkpoint of another run is refused."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from dreamwarp.config_io import config_from_dict, config_to_json
from dreamwarp.learn.runners import dreamer, teacher
from dreamwarp.learn.runners.checkpoint import CheckpointError
from dreamwarp.learn.runners.run_settings import (
    RESUMABLE,
    RUN_FLAGS,
    ResumeConflictError,
    check_checkpoint_config,
    config_differences,
    resumed_config,
    runner_config,
)

# config.json of a tiny box teacher run and a tiny Dreamer run (1 iteration each), written by commit b71f897
OLD = Path(__file__).parent / "run_configs"


@pytest.mark.parametrize("name, cls", [("teacher_b71f897.json", teacher.TeacherRunConfig),
                                       ("dreamer_b71f897.json", dreamer.DreamerRunConfig)])
def test_config_json_of_an_older_run_reads_and_writes_back_the_same(name, cls):
    text = (OLD / name).read_text()
    cfg = config_from_dict(cls, json.loads(text), where=name)
    assert cfg.object_name == "box" and cfg.iterations == 1 and cfg.device == "cpu"
    assert config_to_json(cfg) == text  # the same keys and values: the layout on disk is unchanged


def test_every_run_type_shares_the_tables():
    from dreamwarp.learn.runners import student

    for module in (teacher, dreamer, student):
        assert module.RESUMABLE is RESUMABLE
        assert {k: module.FLAGS[k] for k in RUN_FLAGS} == RUN_FLAGS
        assert module.PATH_FIELDS[:3] == ("data", "assets", "scene")
    assert student.PATH_FIELDS[3:] == ("world_model", "reference_data") and student.FLAGS["teachers"] == "--teacher"
    assert teacher.FLAGS["ppo.learning_rate"] == "--lr" and dreamer.FLAGS["replay.train_ratio"] == "--train-ratio"


def test_a_resume_takes_only_the_resumable_settings():
    saved = teacher.TeacherRunConfig(num_envs=4, iterations=10, seed=3)
    given = dataclasses.replace(saved, iterations=20, device="cuda:0", time_limit_s=60.0)
    out = resumed_config(saved, given, "RUN")
    assert (out.iterations, out.device, out.time_limit_s, out.num_envs, out.seed) == (20, "cuda:0", 60.0, 4, 3)
    with pytest.raises(ResumeConflictError, match=r"resume of RUN: .*num_envs: 8 \(the run has 4\); seed: 5 \(the run has 3\)"):
        resumed_config(saved, dataclasses.replace(given, num_envs=8, seed=5), "RUN")


def test_many_differences_are_listed_five_then_counted():
    saved = teacher.TeacherRunConfig()
    other = dataclasses.replace(saved, num_envs=1, seed=1, solver="x", object_mass_scale=2.0, action_mode="residual",
                                residual_scale=0.5, segments="still")
    assert len(config_differences(saved, other, ignore=RESUMABLE)) == 7
    with pytest.raises(ResumeConflictError) as e:
        resumed_config(saved, other, "RUN")
    assert str(e.value).endswith("; 2 more") and str(e.value).count("(the run has") == 5


def test_a_checkpoint_must_carry_its_folders_config():
    cfg = dreamer.DreamerRunConfig()
    check_checkpoint_config({}, cfg, "m.pt", "config.json")  # no config in the checkpoint: nothing to compare
    check_checkpoint_config({"config": dataclasses.replace(cfg, iterations=99, device="cuda")}, cfg, "m.pt", "c.json")
    with pytest.raises(CheckpointError, match=r"m.pt was trained with other settings than c.json holds \(seed: 4 in the "
                                              r"checkpoint, 0 in config.json\): the folder's config.json belongs to another run"):
        check_checkpoint_config({"config": dataclasses.replace(cfg, seed=4)}, cfg, "m.pt", "c.json")


def test_runner_config_of_a_run_config(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    cfg = teacher.TeacherRunConfig(iterations=7, save_interval=3, seed=2, time_limit_s=5.0, save_every_s=9.0)
    rc = runner_config(cfg)
    assert (rc.num_iterations, rc.save_interval, rc.seed, rc.time_limit_s, rc.save_every_s) == (7, 3, 2, 5.0, 9.0)
    assert rc.progress_bar and rc.tensorboard
    other = runner_config(cfg, main=False)
    assert not other.progress_bar and not other.tensorboard
    monkeypatch.setenv("CI", "1")
    assert not runner_config(cfg).progress_bar and runner_config(cfg).tensorboard


def test_weights_that_do_not_fit_name_the_checkpoint():
    import torch

    from dreamwarp.learn.runners.run_settings import weights_of

    net = torch.nn.Linear(3, 2)
    with weights_of("m.pt", "fits"):
        net.load_state_dict(torch.nn.Linear(3, 2).state_dict())  # fits: nothing raised
    with pytest.raises(CheckpointError, match=r"^m.pt: its policy does not fit c.json \(RuntimeError: Error\(s\) in loading"):
        with weights_of("m.pt", "its policy does not fit c.json"):
            net.load_state_dict(torch.nn.Linear(4, 2).state_dict())
    with pytest.raises(CheckpointError, match=r"^m.pt: x \(KeyError: 'policy'\)$"):
        with weights_of("m.pt", "x"):
            {}["policy"]
    with pytest.raises(ValueError, match="^other$") as e:  # not one of the errors it names: passed on as it is
        with weights_of("m.pt", "x", (KeyError,)):
            raise ValueError("other")
    assert e.type is ValueError  # (a CheckpointError is a ValueError too)


def test_the_config_beside_a_checkpoint_is_named_when_missing_or_malformed(tmp_path):
    from dreamwarp.config_io import ConfigError
    from dreamwarp.learn.runners.run_settings import config_beside

    ckpt = tmp_path / "model_000001.pt"
    with pytest.raises(FileNotFoundError, match=r"config.json: a Dreamer checkpoint needs the run's config.json beside it"):
        config_beside(ckpt, dreamer.DreamerRunConfig, "Dreamer")
    (tmp_path / "config.json").write_text("{")
    with pytest.raises(ConfigError, match=r"config.json: malformed JSON"):
        config_beside(ckpt, dreamer.DreamerRunConfig, "Dreamer")
    (tmp_path / "config.json").write_text((OLD / "teacher_b71f897.json").read_text())
    assert config_beside(ckpt, teacher.TeacherRunConfig, "teacher").object_name == "box"
    with pytest.raises(ConfigError, match=r"config.json: unknown keys? .*network"):  # a teacher's config is no Dreamer's
        config_beside(ckpt, dreamer.DreamerRunConfig, "Dreamer")


def test_a_resume_continues_from_the_newest_good_checkpoint_with_the_merged_config(tmp_path):
    from dreamwarp.learn.runners.checkpoint import NoCheckpointError, checkpoint_path, save_checkpoint
    from dreamwarp.learn.runners.on_policy import CHECKPOINT_KEYS
    from dreamwarp.learn.runners.run_settings import resume_run

    saved = teacher.TeacherRunConfig(num_envs=4, iterations=10)
    with pytest.raises(NoCheckpointError, match=r"--resume: .*run has no model_\*\.pt checkpoint"):
        resume_run(saved, saved, tmp_path / "run")
    for it in (1, 2):
        save_checkpoint(checkpoint_path(tmp_path / "run", it), {k: it for k in CHECKPOINT_KEYS})
    checkpoint_path(tmp_path / "run", 3).write_bytes(b"truncated")  # newest, corrupt: skipped (left in place here)
    cfg, (path, state) = resume_run(saved, dataclasses.replace(saved, iterations=20), tmp_path / "run", move_corrupt=False)
    assert cfg == dataclasses.replace(saved, iterations=20)
    assert path.name == "model_000002.pt" and state["iteration"] == 2 and checkpoint_path(tmp_path / "run", 3).exists()
    with pytest.raises(ResumeConflictError, match="num_envs"):
        resume_run(saved, dataclasses.replace(saved, num_envs=2), tmp_path / "run")
