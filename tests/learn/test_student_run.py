# SPDX-License-Identifier: MIT
"""The student run end to end on the CPU through the real HoiEnv (tiny sizes): presets and config resolution, a
resumed run equal to an uninterrupted one, the run-folder rules, ``train-student`` flags reaching config.json, a
warm-started frozen world model, and ``dreamwarp eval`` of a student checkpoint."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.commands._checkpoints import run_kind
from dreamwarp.config_io import (
    config_from_dict,
    config_to_dict,
    replace_fields,
    save_config_json,
)
from dreamwarp.data.dataset import load_clips
from dreamwarp.errors import UserError
from dreamwarp.learn.runners import student as sr
from dreamwarp.learn.runners.checkpoint import (
    CheckpointError,
    RunExistsError,
    latest_checkpoint,
    load_checkpoint,
)
from dreamwarp.learn.runners.metrics_sink import read_metrics
from dreamwarp.learn.runners.student import (
    StudentRunConfig,
    load_student,
    resolve_config,
    train_student,
)
from dreamwarp.learn.runners.teacher import ResumeConflictError, TeacherRunConfig
from dreamwarp.models.wm_config import preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _small(teacher: str | None = None, **overrides) -> StudentRunConfig:
    """The tiny preset shrunk to 2 envs x 4 steps, one checkpoint per iteration, every phase from iteration 2."""
    sizes = {"num_envs": 2, "iterations": 4, "save_interval": 1, "episode_length": 12, **overrides}
    cfg = StudentRunConfig.from_preset("tiny", teachers=[teacher] if teacher else [], **sizes)
    a = cfg.algorithm
    alg = dataclasses.replace(a, ppo=dataclasses.replace(a.ppo, horizon=4, minibatch_size=8, mini_epochs=1),
                              rl=dataclasses.replace(a.rl, warmup=1, ramp=1), wm=dataclasses.replace(a.wm, warmup_env_steps=8))
    return dataclasses.replace(cfg, algorithm=alg)


# ------------------------------------------------------------------ config
def test_presets_scale_every_phase_and_gpu_1k_is_dreammimics():
    g = StudentRunConfig.from_preset("gpu-1k")
    p, a = g.algorithm.ppo, g.algorithm
    assert (g.num_envs, p.horizon, p.minibatch_size, p.mini_epochs, p.learning_rate) == (1024, 16, 4096, 6, 2e-5)  # E.2
    assert (a.rl.warmup, a.rl.ramp, a.rl.final) == (5000, 2000, 0.1) and g.wm_preset == "default"  # G.4, G.1
    assert (a.pcg.rho_max, a.pcg.rho_min, a.pcg.mode) == (0.8, 0.3, "pcg") and g.init.student_only
    t = StudentRunConfig.from_preset("tiny")
    steps = t.num_envs * t.algorithm.ppo.horizon
    assert t.algorithm.rl.warmup + t.algorithm.rl.ramp < t.iterations  # c_RL = 0, the ramp and c_RL = 0.1 all run
    assert t.algorithm.wm.warmup_env_steps < 4 * steps < t.iterations * steps  # the world model updates early
    assert t.episode_length < min(c.num_frames for c in load_clips(None).clips)  # the PSI curriculum takes part
    with pytest.raises(KeyError, match="gpu-1k"):
        StudentRunConfig.from_preset("huge")


def test_one_setting_one_place_and_the_config_round_trips():
    cfg = StudentRunConfig(wm_mode="frozen", episode_length=50)
    assert cfg.algorithm.wm.train is False and cfg.init.rollout_length == 50
    assert replace_fields(cfg, {"algorithm.wm.train": True}).algorithm.wm.train is False  # wm_mode decides
    assert replace_fields(cfg, {"wm_mode": "online"}).algorithm.wm.train is True
    with pytest.raises(ValueError, match="wm_mode"):
        StudentRunConfig(wm_mode="sometimes")
    full = dataclasses.replace(cfg, teachers=["/t/model_000001.pt"], wm_config=sr.new_world_model_config("tiny"))
    assert config_from_dict(StudentRunConfig, json.loads(json.dumps(config_to_dict(full)))) == full


def test_resolution_takes_the_teachers_settings_and_refuses_conflicts():
    box = TeacherRunConfig(object_name="box")
    cfg = resolve_config(StudentRunConfig.from_preset("tiny", teachers=["t.pt"]), [box])
    assert (cfg.object_name, cfg.action_mode, cfg.residual_scale, cfg.solver, cfg.data) == ("box", "absolute", 1.0,
                                                                                            "mujoco_warp", None)
    w = cfg.wm_config
    assert (w.prop_dim, w.action_dim, w.image_shape, w.heads.ig_dim) == (1041 + 154, 153, (2, 32, 32), 156)
    assert w.feature.predictions == "raw" and cfg.algorithm.wm.freeze_head_normalizers == "never"  # a new model
    assert cfg.policy.obs_dim == 1041 + 154 + w.rssm.deter + 185 == 1041 + 154 + cfg.policy.latent_dim + cfg.policy.pred_dim
    assert resolve_config(cfg, [box]) == cfg  # idempotent: a resumed run's saved config resolves to itself
    with pytest.raises(UserError, match="action_mode 'residual' differs"):
        resolve_config(dataclasses.replace(cfg, action_mode="residual"), [box])
    chair = TeacherRunConfig(object_name="chair", data="/other/clips")
    with pytest.raises(UserError, match="differ in data"):
        resolve_config(StudentRunConfig(teachers=["a", "b"]), [box, chair])
    with pytest.raises(UserError, match="each teacher's env tracks its own object"):
        resolve_config(StudentRunConfig(teachers=["a", "b"], object_name="box", data="/d"), [box, chair])
    two = resolve_config(StudentRunConfig(teachers=["a", "b"], data="/d"), [box, TeacherRunConfig(object_name="chair")])
    assert two.object_name is None and two.data == "/d"
    with pytest.raises(UserError, match="needs at least one teacher"):
        resolve_config(StudentRunConfig(), [])
    with pytest.raises(UserError, match="prop_dim 12"):
        sr.check_world_model(preset("tiny"), "wm")
    assert sr.split_envs(5, 2) == [3, 2]
    with pytest.raises(UserError, match="fewer than the 3 teachers"):
        sr.split_envs(2, 3)


# ------------------------------------------------------------------ runs
def _flat(x, prefix: str = "") -> dict:
    if isinstance(x, dict):
        return {k: v for key, val in x.items() for k, v in _flat(val, f"{prefix}/{key}").items()}
    if isinstance(x, (list, tuple)):
        return {k: v for i, val in enumerate(x) for k, v in _flat(val, f"{prefix}/{i}").items()}
    return {prefix: x}


def _same(a, b) -> None:
    fa, fb = _flat(a), _flat(b)
    assert fa.keys() == fb.keys()
    for k, v in fa.items():
        if isinstance(v, torch.Tensor):
            assert torch.equal(v, fb[k]), k
        else:
            assert v == fb[k], k


@pytest.mark.slow
def test_resumed_run_equals_an_uninterrupted_one(tiny_teacher_run, tmp_path, capsys):
    teacher = str(latest_checkpoint(tiny_teacher_run))
    straight = train_student(_small(teacher), tmp_path / "a")
    hist = straight.history
    assert hist[-1]["loss/wm/updates"] > 0 and hist[-1]["loss/c_rl"] > 0  # imitation, WM updates and RL all ran
    train_student(_small(teacher, iterations=2), tmp_path / "b")
    resumed = train_student(_small(teacher), tmp_path / "b", resume=True)
    assert resumed.iteration == 4 and len(resumed.history) == 2
    for ha, hb in zip(hist[2:], resumed.history):
        assert {k: v for k, v in ha.items() if not k.startswith("perf/")} == \
            {k: v for k, v in hb.items() if not k.startswith("perf/")}
    lines = read_metrics(tmp_path / "b")
    assert [m["iteration"] for m in lines] == [1, 2, 3, 4]
    a, b = (load_checkpoint(p / "model_000004.pt") for p in (tmp_path / "a", tmp_path / "b"))
    _same(a["algorithm"], b["algorithm"])
    _same(a["env"], b["env"])
    st = a["algorithm"]
    assert {"policy", "optimizer", "student"} <= set(st) and "normalizer.mean" in st["policy"]
    assert {"pcg", "wm"} <= set(st["student"]) and {"model", "optim"} <= set(st["student"]["wm"]["trainer"])
    assert st["student"]["wm"]["replay"] is not None
    # the run folder: a second run is refused, a resume cannot change the run's own settings
    with pytest.raises(RunExistsError):
        train_student(_small(teacher), tmp_path / "a")
    with pytest.raises(ResumeConflictError, match="num_envs"):
        train_student(_small(teacher, num_envs=3), tmp_path / "a", resume=True)
    assert main(["train-student", "--out", str(tmp_path / "a"), "--resume", "--num-envs", "3"]) == 2
    assert "cannot change --num-envs 3 (the run has 2)" in capsys.readouterr().err
    assert main(["train-student", "--out", str(tmp_path / "c")]) == 2
    assert "needs at least one teacher" in capsys.readouterr().err
    # load_student: the run's weights; a config.json of another run is an error naming the files
    policy, model, cfg = load_student(tmp_path / "a" / "model_000004.pt")
    _same(policy.state_dict(), straight.alg.policy.state_dict())
    _same(model.state_dict(), straight.alg.wm.model.state_dict())
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(tmp_path / "a" / "model_000004.pt", other)
    save_config_json(other / "config.json", dataclasses.replace(cfg, seed=5))
    with pytest.raises(CheckpointError, match="seed"):
        load_student(other / "model_000004.pt")


def _short_clips(folder: Path, frames: int = 10) -> Path:
    """The first frames of two embedded box clips, as clip files."""
    folder.mkdir()
    for clip in [c for c in load_clips(None).clips if c.object_name == "box"][:2]:
        cut = {f.name: getattr(clip, f.name)[:frames] for f in dataclasses.fields(clip)
               if isinstance(getattr(clip, f.name), torch.Tensor)}
        dataclasses.replace(clip, **cut).save(folder / f"{clip.name}.pt")
    return folder


def _wm_run(folder: Path, seed: int) -> WorldModel:
    """A folder laid out as a train-wm run of a world model that fits the student env (weights from ``seed``)."""
    folder.mkdir()
    cfg = sr.new_world_model_config("tiny")
    torch.manual_seed(seed)
    model = WorldModel(cfg)
    cfg.to_json(folder / "config.json")
    torch.save({"trainer": {"model": model.state_dict()}, "step": 0}, folder / "checkpoint.pt")
    return model


@pytest.mark.slow
def test_cli_flags_warm_start_frozen_world_model_and_eval(tiny_teacher_run, tmp_path, monkeypatch, capsys):
    small = _small()
    monkeypatch.setattr(StudentRunConfig, "from_preset", classmethod(
        lambda cls, name, **kw: dataclasses.replace(small, **{k: v for k, v in kw.items() if v is not None})))
    wm = _wm_run(tmp_path / "wm", seed=123)
    out = tmp_path / "run"
    assert main(["train-student", "--teacher", str(tiny_teacher_run), "--world-model", str(tmp_path / "wm"),
                 "--out", str(out), "--iterations", "1", "--wm", "frozen", "--schedule", "fixed",
                 "--no-psi-student-only", "--lr", "3e-4"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["teachers"] == [str(latest_checkpoint(tiny_teacher_run).absolute())]  # a folder -> its newest
    assert saved["world_model"] == str((tmp_path / "wm").absolute()) and saved["wm_mode"] == "frozen"
    assert saved["algorithm"]["wm"]["train"] is False and saved["algorithm"]["pcg"]["mode"] == "fixed"
    assert saved["algorithm"]["ppo"]["learning_rate"] == 3e-4 and saved["init"]["student_only"] is False
    assert saved["algorithm"]["wm"]["freeze_head_normalizers"] == "start"  # warm-started: frozen from the start
    assert run_kind(saved) == "student" and (out / "metrics.jsonl").is_file()
    _, model, _ = load_student(latest_checkpoint(out))
    _same(model.state_dict(), wm.state_dict())  # warm start, then frozen: the world model is the run's exactly
    # eval takes the student checkpoint as a teacher's: one env per (clip, repeat), camera on, its own jitter each
    data = _short_clips(tmp_path / "clips")
    assert main(["eval", str(out), "--data", str(data), "--repeats", "2", "--out", str(tmp_path / "ev")]) == 0
    assert "| box | 2 |" in capsys.readouterr().out
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["summary"]["all"]["clips"] == 2 and all(0 < c["steps"] <= 10 for c in summary["clips"])
    env = sr.make_env(load_student(latest_checkpoint(out))[2], num_envs=4)
    assert env.cfg.camera and env.cfg.groups == sr.EVAL_GROUPS
    assert len(set(env.camera.jitter_pitch.tolist())) == 4  # one draw per env: per (clip, repeat)
    # a teacher-only command refuses a student checkpoint with one line
    assert main(["record-rollouts", str(out), "--out", str(tmp_path / "r"), "--steps", "2", "--num-envs", "1"]) == 2
    assert "is a student run" in capsys.readouterr().err
