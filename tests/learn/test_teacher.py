# SPDX-License-Identifier: MIT
"""Teacher runs end to end on the CPU: train, resume to the same iteration count, evaluate (tiny sizes)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.teacher import (
    TeacherRunConfig,
    load_teacher,
    train_teacher,
)


@pytest.mark.slow
def test_train_resume_and_eval(tiny_teacher_run, tiny_teacher_config, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(tiny_teacher_run, out)  # the shared one-iteration run; resumed here in a copy
    assert latest_checkpoint(out).name == "model_000001.pt"
    saved = json.loads((out / "config.json").read_text())
    assert saved["object_name"] == "box" and saved["ppo"]["horizon"] == 4 and saved["iterations"] == 1
    # resume continues from the checkpoint with the saved config, to the new total
    runner = train_teacher(tiny_teacher_config(iterations=2), out, resume=True)
    assert runner.iteration == 2 and latest_checkpoint(out).name == "model_000002.pt"
    policy, cfg = load_teacher(latest_checkpoint(out))
    assert cfg.object_name == "box" and policy.obs_dim == 3198
    # eval: one env per clip from frame 0, the paper-layout table and the files
    code = main(["eval", str(latest_checkpoint(out)), "--out", str(tmp_path / "ev")])
    text = capsys.readouterr().out
    assert code == 0 and "| box | 4 |" in text and "Succ / Time / E_r / E_o" in text
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["summary"]["all"]["clips"] == 4
    assert all(0 < c["steps"] <= c["length"] for c in summary["clips"])


def test_checkpoint_without_config_is_a_clear_error(tmp_path):
    (tmp_path / "model_000001.pt").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="config.json"):
        load_teacher(tmp_path / "model_000001.pt")


def test_several_objects_need_a_choice(tmp_path, capsys):
    assert main(["train-teacher", "--out", str(tmp_path / "r"), "--iterations", "1"]) == 2
    assert "several objects" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_overrides_reach_the_saved_config(tmp_path, monkeypatch, tiny_teacher_config):
    """--lr, --actor-output-gain, --compile and --time-limit end up in the run's config.json (a zero
    time limit stops after the first iteration and still saves it)."""
    import dreamwarp.learn.runners.teacher as teacher

    small = tiny_teacher_config()
    monkeypatch.setattr(teacher.TeacherRunConfig, "from_preset", classmethod(
        lambda cls, preset, **kw: dataclasses.replace(small, **{k: v for k, v in kw.items() if v is not None})))
    out = tmp_path / "r"
    assert main(["train-teacher", "--object", "box", "--out", str(out), "--iterations", "5", "--lr", "1e-4",
                 "--actor-output-gain", "0.01", "--no-compile", "--time-limit", "0"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["ppo"]["learning_rate"] == 1e-4 and saved["network"]["actor_output_gain"] == 0.01
    assert saved["compile"] is False and saved["time_limit_s"] == 0.0
    assert latest_checkpoint(out).name == "model_000001.pt"


@pytest.mark.slow
def test_still_segments_train_and_evaluate(tmp_path, monkeypatch, tiny_teacher_config):
    """--segments still trains on the still phases of the clips, is saved with the run, and eval follows
    it unless told otherwise (one row per segment vs one per whole clip)."""
    import dreamwarp.learn.runners.teacher as teacher
    from dreamwarp.data.dataset import load_clips
    from dreamwarp.data.segments import still_segments

    small = tiny_teacher_config()
    monkeypatch.setattr(teacher.TeacherRunConfig, "from_preset", classmethod(
        lambda cls, preset, **kw: dataclasses.replace(small, **{k: v for k, v in kw.items() if v is not None})))
    out = tmp_path / "r"
    assert main(["train-teacher", "--object", "box", "--out", str(out), "--segments", "still", "--time-limit", "0"]) == 0
    assert json.loads((out / "config.json").read_text())["segments"] == "still"
    expected = sorted(s.name for s in still_segments(c for c in load_clips(None).clips if c.object_name == "box"))
    assert sorted(c.name for c in teacher.select_clips(load_teacher(latest_checkpoint(out))[1])) == expected
    assert main(["eval", str(latest_checkpoint(out)), "--out", str(tmp_path / "ev")]) == 0
    clips = json.loads((tmp_path / "ev" / "summary.json").read_text())["clips"]
    assert sorted(c["name"] for c in clips) == expected and all(c["length"] >= 20 for c in clips)
    import dreamwarp.eval.evaluate as evaluate  # --segments whole reaches the evaluated config

    seen = []
    monkeypatch.setattr(evaluate, "evaluate_policy", lambda policy, cfg, **kw: seen.append(cfg) or (_ for _ in ()).throw(ValueError("stop")))
    assert main(["eval", str(latest_checkpoint(out)), "--segments", "whole", "--out", str(tmp_path / "ew")]) == 2
    assert seen[0].segments == "whole" and len(teacher.select_clips(seen[0])) == 4
    with pytest.raises(ValueError, match="segments"):
        TeacherRunConfig(segments="moving")


@pytest.mark.slow
def test_rollout_returns_compares_policies_on_the_same_starts(tiny_teacher_config):
    """Two calls with the same policy give the same numbers although the first one's episodes
    updated the PSI buffer; the episode return is the per-episode sum of the step rewards."""
    from dreamwarp.eval.policy_adapter import rollout_returns
    from dreamwarp.learn.runners.teacher import make_env

    env = make_env(tiny_teacher_config(), num_envs=3)
    psi = env.psi.state_dict()
    first = rollout_returns(env, None, 12)
    assert all(torch.equal(a, b) for a, b in zip(psi.values(), env.psi.state_dict().values()))
    assert rollout_returns(env, None, 12) == first
    # independent bookkeeping of the same 12 steps: per-env running sums closed at every episode end
    env.generator.manual_seed(0)
    env.reset()
    run_r, run_l = torch.zeros(3), torch.zeros(3)
    ended_r, ended_l, ended = 0.0, 0.0, 0
    for _ in range(12):
        _, r, term, trunc, _ = env.step(torch.zeros(3, env.num_actions))
        run_r, run_l = run_r + r, run_l + 1
        for i in torch.nonzero(term | trunc).flatten().tolist():
            ended_r, ended_l, ended = ended_r + float(run_r[i]), ended_l + float(run_l[i]), ended + 1
            run_r[i], run_l[i] = 0.0, 0.0
    n = ended + 3
    assert first["episode_length"] == pytest.approx((ended_l + float(run_l.sum())) / n)
    assert first["episode_return"] == pytest.approx((ended_r + float(run_r.sum())) / n, rel=1e-5)
