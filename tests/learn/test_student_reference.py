# SPDX-License-Identifier: MIT
"""The student's reference (docs/student.md#reference; dreamwarp.learn.runners.reference): with ``reference="retarget"`` a run
without a retargeted folder makes one from its teacher into RUN/reference/ (the retarget library's clips exactly),
records it in config.json, keeps it on --resume, trains on those clips, and eval scores its checkpoints against
them unless ``--reference mocap`` (or ``--data``) says otherwise."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import pytest
import torch

from dreamwarp.cli import build_parser, main
from dreamwarp.data.dataset import load_clips
from dreamwarp.errors import UserError
from dreamwarp.eval.evaluate import evaluate_checkpoint
from dreamwarp.learn.runners.retarget import REPORT_NAME, retarget_checkpoint
from dreamwarp.learn.runners import student as sr
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.reference import REFERENCE_DIR, clip_source
from dreamwarp.learn.runners.student import (
    StudentRunConfig,
    load_student,
    train_student,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CUTS = (12, 16, 20)  # frames of three embedded box clips: the tiny teacher (one iteration) completes short ones


def _small(teacher: str, **overrides) -> StudentRunConfig:
    """The tiny preset at 2 envs x 4 steps (as tests/learn/test_student_run.py)."""
    sizes = {"num_envs": 2, "iterations": 1, "save_interval": 1, "episode_length": 12, **overrides}
    cfg = StudentRunConfig.from_preset("tiny", teachers=[teacher], **sizes)
    a = cfg.algorithm
    alg = dataclasses.replace(a, ppo=dataclasses.replace(a.ppo, horizon=4, minibatch_size=8, mini_epochs=1),
                              rl=dataclasses.replace(a.rl, warmup=1, ramp=1), wm=dataclasses.replace(a.wm, warmup_env_steps=8))
    return dataclasses.replace(cfg, algorithm=alg)


def _cut_clips(folder: Path) -> Path:
    folder.mkdir()
    for clip, n in zip([c for c in load_clips(None).clips if c.object_name == "box"], CUTS):
        cut = {f.name: getattr(clip, f.name)[:n] for f in dataclasses.fields(clip) if isinstance(getattr(clip, f.name), torch.Tensor)}
        dataclasses.replace(clip, **cut).save(folder / f"{clip.name}.pt")
    return folder


def test_reference_settings():
    assert StudentRunConfig().reference == "mocap"
    with pytest.raises(ValueError, match="reference must be one of"):
        StudentRunConfig(reference="teacher")
    with pytest.raises(ValueError, match="needs reference 'retarget'"):
        StudentRunConfig(reference_data="/r")
    assert clip_source(StudentRunConfig(data="/m")) == "/m"
    assert clip_source(StudentRunConfig(data="/m", reference="retarget", reference_data="/r")) == "/r"
    assert StudentRunConfig(data="/m", reference="retarget", reference_data="/r").task_config().data == "/r"
    with pytest.raises(UserError, match="without reference_data"):
        StudentRunConfig(reference="retarget").task_config()


def test_train_student_flags(tiny_teacher_run, tmp_path):
    from dreamwarp.commands.train_student import run_config

    args = build_parser().parse_args(["train-student", "--teacher", str(tiny_teacher_run), "--out", str(tmp_path / "r"),
                                      "--reference", "retarget", "--reference-data", "rel/ref"])
    cfg = run_config(args)
    assert (cfg.reference, cfg.reference_data) == ("retarget", str(Path("rel/ref").absolute()))
    assert isinstance(args, argparse.Namespace)


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
def test_retarget_reference_is_made_trained_on_and_evaluated_against(tiny_teacher_run, tmp_path, capsys):
    teacher = str(latest_checkpoint(tiny_teacher_run))
    mocap = _cut_clips(tmp_path / "mocap")
    out = tmp_path / "run"
    train_student(_small(teacher, data=str(mocap), reference="retarget"), out)
    ref = (out / REFERENCE_DIR).absolute()
    saved = json.loads((out / "config.json").read_text())
    assert (saved["reference"], saved["reference_data"], saved["data"]) == ("retarget", str(ref), str(mocap))
    # the folder holds the retarget library's result for this teacher and data, clip for clip
    expected = retarget_checkpoint(teacher, data=str(mocap))
    made = {c.name: c for c in load_clips(ref).clips}
    assert sorted(made) == sorted(c.name for c in expected.clips) and made, expected.summary()
    for c in expected.clips:
        torch.testing.assert_close(made[c.name].body_pos, c.body_pos)
    assert json.loads((ref / REPORT_NAME).read_text())["summary"] == expected.summary()
    # the run's env tracks the retargeted clips, not the MoCap ones
    cfg = load_student(latest_checkpoint(out))[2]
    tracked = {c.name: c for c in sr.select_clips(cfg)}
    assert tracked.keys() == made.keys()
    source = {c.name: c for c in load_clips(mocap).clips}
    name = next(iter(made))
    torch.testing.assert_close(tracked[name].body_pos, made[name].body_pos)
    assert not torch.allclose(tracked[name].body_pos[1:], source[name].body_pos[1:].to(tracked[name].body_pos), atol=1e-4)
    # --resume keeps the run's folder (reference_data left unset by the caller)
    train_student(_small(teacher, data=str(mocap), reference="retarget", iterations=2), out, resume=True)
    assert json.loads((out / "config.json").read_text())["reference_data"] == str(ref)
    # eval: the run's reference by default, the MoCap clips on request
    ckpt = str(latest_checkpoint(out))
    on_ref = evaluate_checkpoint(ckpt)
    assert on_ref.reference == {"reference": "retarget", "clips": str(ref)}
    assert sorted(r.name for r in on_ref.results) == sorted(made)
    on_mocap = evaluate_checkpoint(ckpt, reference="mocap")
    assert on_mocap.reference == {"reference": "mocap", "clips": str(mocap)}
    assert len(on_mocap.results) == len(CUTS)
    errs = {r.name: r.human_error_cm for r in on_mocap.results}
    assert any(abs(errs[r.name] - r.human_error_cm) > 1e-3 for r in on_ref.results)  # E_r against other clips
    with pytest.raises(UserError, match="--reference-data"):
        evaluate_checkpoint(ckpt, reference="retarget", data=str(mocap))
    # the command records the reference in summary.json
    assert main(["eval", ckpt, "--reference", "mocap", "--out", str(tmp_path / "ev"), "--json"]) == 0
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert (summary["meta"]["reference"], summary["meta"]["clips"]) == ("mocap", str(mocap))
    capsys.readouterr()


def _intermimic_like(folder: Path, shift: tuple[float, float, float] = (0.03, -0.02, -0.04)) -> Path:
    """The embedded box clips as an InterMimic-style retargeted set: every position moved by ``shift`` (a
    "correction" an independent check can see), frame 0 blank but for the contact labels."""
    from dreamwarp.data.clip import BODY_POS, CONTACT, OBJ_POS, ROOT_POS

    folder.mkdir()
    d = torch.tensor(shift)
    for clip in (c for c in load_clips(None).clips if c.object_name == "box"):
        raw = clip.to_tensor().clone()
        raw[:, ROOT_POS] += d
        raw[:, OBJ_POS] += d
        raw[:, BODY_POS] = (raw[:, BODY_POS].reshape(-1, 52, 3) + d).reshape(raw.shape[0], -1)
        labels = raw[0, CONTACT].clone()
        raw[0] = 0.0
        raw[0, CONTACT] = labels
        torch.save(raw, str(folder / f"{clip.name}.pt"))
    return folder


def test_teacher_reads_mocap_while_the_student_reads_the_retarget(tiny_teacher_config, tmp_path):
    """--reference retarget: the teacher group is the one a MoCap-reference env computes at the aligned frame (the
    retargeted clip's frame k = the MoCap clip's frame k + 1 for InterMimic's layout), while the student's goal group
    and the tracked reference (reward, terminations, resets) are the retargeted clips'."""
    teacher = tiny_teacher_config("box")
    ref = _intermimic_like(tmp_path / "ref")
    base = dict(teachers=[], num_envs=2, iterations=1, episode_length=12)
    mocap_cfg = sr.resolve_config(StudentRunConfig.from_preset("tiny", **base), [teacher])
    retarget_cfg = sr.resolve_config(StudentRunConfig.from_preset("tiny", **base, reference="retarget",
                                                                  reference_data=str(ref)), [teacher])
    env_m, env_r = sr.make_train_env(mocap_cfg, [teacher]), sr.make_train_env(retarget_cfg, [teacher])
    assert env_m.teacher_motion is env_m.motion and env_r.teacher_motion is not env_r.motion
    assert env_r.motion.names == env_r.teacher_motion.names
    ids_r = torch.tensor([0, env_r.motion.num_clips - 1])
    ids_m = torch.tensor([env_m.motion.names.index(env_r.motion.names[int(i)]) for i in ids_r])
    frames = torch.tensor([3, 7])
    env_r.set_clips(ids_r, frames)
    sim = env_r.sim_state()
    obs_r = env_r._observe(sim, ["teacher", "goal"], ids_r, frames)
    obs_m = env_m._observe(sim, ["teacher", "goal"], ids_m, frames + 1)  # the same state, the aligned MoCap frame
    torch.testing.assert_close(obs_r["teacher"], obs_m["teacher"], rtol=0, atol=1e-5)
    assert (obs_r["goal"] - obs_m["goal"]).abs().max() > 1e-2  # the student's goal reads the moved clips
    # the tracked reference (reward, terminations, resets) is the retargeted clip: positions moved by the shift
    r = env_r.motion.reference(ids_r, frames).root_pos[:, 0]
    m = env_m.motion.reference(ids_m, frames + 1).root_pos[:, 0]
    torch.testing.assert_close(r - m, torch.tensor([[0.03, -0.02, -0.04]] * 2), rtol=0, atol=1e-5)
    torch.testing.assert_close(sim.root_pos, r, rtol=0, atol=1e-4)  # set_clips reset onto the retargeted frame
    one = sr.make_env(retarget_cfg, num_envs=2, clips=sr.select_clips(retarget_cfg, teacher), groups=("teacher", "goal"))
    assert one.teacher_motion is not one.motion  # an env built with the teacher group reads the MoCap there too
    assert torch.equal(one.teacher_motion.data["body_pos"], env_r.teacher_motion.data["body_pos"])


def test_reference_data_kind_is_detected(tmp_path):
    """--reference-data: our own retarget folder (retarget.json), InterMimic's layout (blank frame 0), or a clear error
    for MoCap clips given as the reference."""
    from dreamwarp.learn.runners.reference import reference_kind

    ours = _cut_clips(tmp_path / "ours")
    (ours / REPORT_NAME).write_text("{}\n")
    assert reference_kind(ours) == "dreamwarp" and reference_kind(next(ours.glob("*.pt"))) == "dreamwarp"
    theirs = _intermimic_like(tmp_path / "theirs")
    assert reference_kind(theirs) == "intermimic"
    assert reference_kind(next(theirs.glob("*.pt"))) == "intermimic"  # one file of that layout
    with pytest.raises(UserError, match="neither a dreamwarp retarget folder"):
        reference_kind(_cut_clips(tmp_path / "mocap"))
    with pytest.raises(UserError, match="no such file"):
        reference_kind(tmp_path / "missing")
    cfg = StudentRunConfig(reference="retarget", reference_data=str(tmp_path / "mocap"))
    with pytest.raises(UserError, match="neither"):
        sr.ensure_reference(cfg, tmp_path / "run", make=False)
    assert sr.ensure_reference(dataclasses.replace(cfg, reference_data=str(theirs)), tmp_path / "run").reference_data == str(theirs)


def test_gpu_presets_and_the_pipeline_default_to_the_retarget():
    from dreamwarp.pipeline.presets import PRESETS
    from dreamwarp.pipeline.stages import PipelineConfig

    assert StudentRunConfig.from_preset("gpu-1k").reference == "retarget"
    assert StudentRunConfig.from_preset("tiny").reference == "mocap"
    assert PRESETS["gpu-1k"].student_reference == "retarget"
    assert PRESETS["tiny"].student_reference == "mocap"  # a teacher of minutes completes no clip to retarget
    assert PipelineConfig().reference is None  # None: the preset's
    args = build_parser().parse_args(["pipeline", "--out", "o", "--reference-data", "r"])
    assert args.reference is None and args.reference_data == "r"


def test_the_pipeline_student_stage_takes_the_reference():
    """The pipeline's student stage config: the preset's reference, PipelineConfig's --reference / --reference-data."""
    from types import SimpleNamespace

    from dreamwarp.pipeline.presets import PRESETS
    from dreamwarp.pipeline.stages import PipelineConfig, _student_config

    rec = SimpleNamespace(checkpoint="/t/model_000001.pt")
    ctx = lambda preset, **c: SimpleNamespace(preset=PRESETS[preset], cfg=PipelineConfig(preset=preset, **c),  # noqa: E731
                                              records={"teacher": rec, "world_model": rec})
    assert (_student_config(ctx("gpu-1k"), None).reference, _student_config(ctx("tiny"), None).reference) == ("retarget", "mocap")
    assert _student_config(ctx("gpu-1k", reference="mocap"), None).reference == "mocap"
    cfg = _student_config(ctx("tiny", reference_data="/r"), None)
    assert (cfg.reference, cfg.reference_data) == ("retarget", "/r")
