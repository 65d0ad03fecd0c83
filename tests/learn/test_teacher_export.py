# SPDX-License-Identifier: MIT
"""``dreamwarp export``: a teacher checkpoint's policy alone (<= 16 MiB) that every teacher consumer accepts, acting as
the checkpoint does; a corrupt or foreign file is one clear error."""

from __future__ import annotations

import argparse
import dataclasses
import json

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint
from dreamwarp.config_io import config_to_dict
from dreamwarp.errors import UserError
from dreamwarp.learn.runners.checkpoint import CheckpointError, latest_checkpoint, save_checkpoint, save_config
from dreamwarp.learn.runners.teacher import TeacherRunConfig, load_teacher, make_policy
from dreamwarp.learn.runners.teacher_export import (
    MAX_EXPORT_BYTES,
    export_teacher,
    is_exported_teacher,
    load_exported_teacher,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def exported(tiny_teacher_run, tmp_path_factory):
    """(checkpoint, exported file, the command's JSON) of the session's tiny teacher."""
    ckpt = latest_checkpoint(tiny_teacher_run)
    out = tmp_path_factory.mktemp("export") / "teacher.pt"
    assert main(["export", str(ckpt), "--out", str(out), "--json"]) == 0
    return ckpt, out


def _obs(policy, rows: int = 64, seed: int = 1) -> torch.Tensor:
    """Observations spread around the normaliser's statistics (some beyond its clip)."""
    g = torch.Generator().manual_seed(seed)
    n = policy.actor_normalizer
    return (n.mean + 3.0 * torch.randn(rows, policy.obs_dim, generator=g, dtype=torch.float64) * n.var.sqrt()).float()


def test_export_is_small_and_acts_as_the_checkpoint(exported):
    ckpt, out = exported
    assert is_exported_teacher(out) and not is_exported_teacher(ckpt)
    assert out.stat().st_size <= MAX_EXPORT_BYTES and out.stat().st_size < ckpt.stat().st_size / 3
    full, cfg_full = load_teacher(ckpt)
    mine, cfg_mine = load_teacher(out)  # the same loader every consumer uses
    assert cfg_mine == cfg_full  # network, env settings, data, object: the run's own config
    obs = _obs(full)
    with torch.no_grad():
        assert torch.equal(mine.mu(obs), full.mu(obs))  # float32 weights: identical actions
        assert torch.equal(mine.act(obs, deterministic=True).actions, full.act(obs, deterministic=True).actions)
        assert torch.equal(mine.value(obs), torch.zeros(len(obs)))  # no critic in the file: a zero one
    for k in ("mean", "var", "count"):
        assert torch.equal(getattr(mine.actor_normalizer, k), getattr(full.actor_normalizer, k))
    assert torch.equal(mine.std, full.std) and not mine.training
    payload = torch.load(out, weights_only=True)
    assert payload["weights_dtype"] == "float32" and not any(k.startswith("critic") for k in payload["policy"])


def test_default_network_fits_16_mib_in_float16(tmp_path):
    """The default [1024, 1024, 512] actor is 18.8 MiB in float32: auto stores float16, within the bound, with a small
    action difference measured against the float32 policy."""
    cfg = TeacherRunConfig(object_name="box")
    torch.manual_seed(0)
    policy = make_policy(cfg)
    policy.update_normalizers(torch.randn(512, policy.obs_dim) * 3.0 + 1.0)
    run = tmp_path / "run"
    save_config(run, cfg)
    ckpt = save_checkpoint(run / "model_000001.pt", {"algorithm": {"policy": policy.state_dict()}, "config": config_to_dict(cfg)})
    with pytest.raises(CheckpointError, match=r"needs 18\.\d MiB even in float32"):
        export_teacher(ckpt, tmp_path / "f32.pt", weights_dtype="float32")
    assert not (tmp_path / "f32.pt").exists()
    info = export_teacher(ckpt, tmp_path / "t.pt")
    assert info.weights_dtype == "float16" and info.bytes <= MAX_EXPORT_BYTES and info.parameters == 4_928_665
    mine, _ = load_exported_teacher(tmp_path / "t.pt")
    obs = _obs(policy)
    with torch.no_grad():
        ref = policy.mu(obs)
        diff = (mine.mu(obs) - ref).abs().max()
    # float16 keeps 11 significant bits: the actions move by ~1e-3 of their scale, not more
    assert 0 < diff <= 2e-3 * ref.abs().max() + 1e-4
    assert 0 < info.max_action_diff <= 2e-3 * ref.abs().max() + 1e-4
    for k in ("mean", "var"):  # the normaliser is kept at full precision
        assert torch.equal(getattr(mine.actor_normalizer, k), getattr(policy.actor_normalizer, k))


def test_eval_retarget_record_and_student_accept_it(exported, tmp_path, monkeypatch):
    ckpt, out = exported
    import dreamwarp.eval.evaluate as ev
    import dreamwarp.learn.runners.retarget as rt
    from dreamwarp.commands.train_student import run_config
    from dreamwarp.learn.rollouts.file import RolloutReader
    from dreamwarp.learn.rollouts.record import record_teacher_rollouts

    full, _ = load_teacher(ckpt)
    obs = _obs(full, 16)

    def same_policy(policy) -> None:
        with torch.no_grad():
            assert torch.equal(policy.mu(obs), full.mu(obs))

    # eval and retarget: the command resolves the file, the library loads it and hands its policy and config on
    seen = {}
    monkeypatch.setattr(ev, "evaluate_policy", lambda policy, cfg, **kw: seen.update(eval=(policy, cfg)) or ev.EvalReport([], {}, 0))
    monkeypatch.setattr(ev, "write_clip_csv", lambda *a, **k: None, raising=False)
    ev.evaluate_checkpoint(str(resolve_policy_checkpoint(out, kinds=("policy", "student"))))
    same_policy(seen["eval"][0])
    assert seen["eval"][1].object_name == "box"
    monkeypatch.setattr(rt, "retarget_policy", lambda policy, cfg, **kw: seen.update(rt=(policy, cfg)) or rt.RetargetResult([], [], {}))
    rt.retarget_checkpoint(str(resolve_policy_checkpoint(out)))
    same_policy(seen["rt"][0])
    # record-rollouts through the command line, then the same recording from the checkpoint: identical data
    assert main(["record-rollouts", str(out), "--out", str(tmp_path / "a"), "--steps", "4", "--num-envs", "2", "--noise", "0"]) == 0
    record_teacher_rollouts(str(ckpt), tmp_path / "b", steps=4, num_envs=2, action_noise=0.0)
    a, b = RolloutReader(tmp_path / "a").load(), RolloutReader(tmp_path / "b").load()
    assert set(a) == set(b)
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), k
    # train-student --teacher: the command line takes the file as a teacher, the student run loads it
    args = argparse.Namespace(out=str(tmp_path / "s"), resume=False)
    monkeypatch.setattr("dreamwarp.commands._config_flags.overrides_from_args", lambda a, cls: {"teachers": [str(out)]})
    cfg = run_config(args)
    assert cfg.teachers == [str(out.absolute())]
    same_policy(load_teacher(cfg.teachers[0])[0])


def test_bad_files_are_one_clear_error(exported, tmp_path, capsys):
    ckpt, out = exported
    cut = tmp_path / "cut.pt"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])  # a truncated copy
    text = tmp_path / "notes.pt"
    text.write_text("not a teacher")
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)  # a torch file of something else
    for bad in (cut, text, foreign):
        capsys.readouterr()
        assert main(["eval", str(bad), "--out", str(tmp_path / "ev")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(bad) in err[0] and "exported by `dreamwarp export`" in err[0], err
        with pytest.raises(UserError, match="neither a teacher exported"):
            resolve_policy_checkpoint(bad)
    with pytest.raises(CheckpointError, match="truncated or not a teacher file"):
        load_exported_teacher(cut)
    with pytest.raises(CheckpointError, match="not a teacher exported"):
        load_exported_teacher(foreign)
    # an exported file whose entries do not fit its config
    payload = torch.load(out, weights_only=True)
    payload["config"]["network"]["actor_hidden"] = [64, 64]
    wrong = tmp_path / "wrong.pt"
    torch.save(payload, wrong)
    with pytest.raises(CheckpointError, match="do not fit the network of its config|has shape"):
        load_teacher(wrong)
    # export refuses what is not a teacher checkpoint, and its own output
    assert main(["export", str(out), "--out", str(tmp_path / "again.pt")]) == 2
    assert "already an exported teacher" in capsys.readouterr().err
    assert main(["export", str(foreign), "--out", str(tmp_path / "x.pt")]) == 2
    assert "neither a teacher exported" in capsys.readouterr().err
    assert main(["export", str(ckpt), "--out", str(out)]) == 2  # exists: no silent overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main(["record-rollouts", str(cut), "--out", str(tmp_path / "r"), "--steps", "2"]) == 2
    assert dataclasses.is_dataclass(load_teacher(out)[1])
    json.dumps(config_to_dict(load_teacher(out)[1]))  # the config is plain JSON again
