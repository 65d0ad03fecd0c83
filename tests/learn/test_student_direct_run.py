# SPDX-License-Identifier: MIT
"""The direct visual students (docs/student.md#direct-visual-students) through the real HoiEnv on the CPU (tiny sizes, the shared tiny
teacher): ``train-student --features resnet18 --signal dagger+rl`` end to end (config.json, a checkpoint that loads
without a world model, ``dreamwarp eval`` of it), and one training iteration of every (encoder x signal), plus the
world-model student's two other signals, on one shared env."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # helpers of the student-run tests (import-mode=importlib)
from test_student_run import _short_clips, _small  # noqa: E402
from update_probe import UpdateProbe, largest_change, snapshot  # noqa: E402

from dreamwarp.cli import main  # noqa: E402
from dreamwarp.errors import UserError  # noqa: E402
from dreamwarp.learn.algorithms.distillation import TeacherEnsemble  # noqa: E402
from dreamwarp.learn.algorithms.student_distillation import StudentDistillation  # noqa: E402
from dreamwarp.learn.runners.checkpoint import latest_checkpoint  # noqa: E402
from dreamwarp.learn.runners.on_policy import (  # noqa: E402
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.learn.runners.student import (  # noqa: E402
    StudentRunConfig,
    build_policy,
    load_student,
    make_train_env,
    resolve_config,
)
from dreamwarp.learn.runners.teacher import load_teacher  # noqa: E402
from dreamwarp.models.direct_student import DirectStudentPolicy  # noqa: E402
from dreamwarp.models.world_model import WorldModel  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
def test_train_student_resnet18_dagger_rl_end_to_end_and_eval(tiny_teacher_run, tmp_path, monkeypatch, capsys):
    small = _small(iterations=3)  # c_RL > 0 from the third update (warm-up 1, ramp 1)
    monkeypatch.setattr(StudentRunConfig, "from_preset", classmethod(
        lambda cls, name, **kw: dataclasses.replace(small, **{k: v for k, v in kw.items() if v is not None})))
    out = tmp_path / "run"
    assert main(["train-student", "--teacher", str(tiny_teacher_run), "--out", str(out), "--features", "resnet18",
                 "--signal", "dagger+rl"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["features"] == "resnet18" and saved["algorithm"]["signal"] == "dagger+rl"
    assert saved["wm_config"] is None and saved["policy"]["latent_dim"] == 512 and saved["policy"]["pred_dim"] == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 3 and rows[-1]["loss/c_rl"] > 0 and "loss/ppo_loss" in rows[-1]  # action matching + PPO
    assert all(math.isfinite(v) for r in rows for k, v in r.items() if k.startswith("loss/"))
    policy, model, _ = load_student(latest_checkpoint(out))
    assert isinstance(policy, DirectStudentPolicy) and model is None and policy.kind == "resnet18"
    data = _short_clips(tmp_path / "clips")
    assert main(["eval", str(out), "--data", str(data), "--out", str(tmp_path / "ev")]) == 0
    assert "| box | 2 |" in capsys.readouterr().out
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["summary"]["all"]["clips"] == 2 and all(0 < c["steps"] <= 10 for c in summary["clips"])


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
def test_every_encoder_and_signal_trains_one_iteration(tiny_teacher_run):
    teacher, tcfg = load_teacher(latest_checkpoint(tiny_teacher_run))
    base = resolve_config(_small(str(latest_checkpoint(tiny_teacher_run)), iterations=1), [tcfg])
    # 4 passes over the batch at lr 1e-4: one Adam step of lr 1e-3 raised ResNet-18's DAgger loss (7.92 -> 8.50), and
    # at lr 1e-3 the rl critic's loss rose on the ViT and the world model (0.023 -> 0.030, 0.0048 -> 0.0075)
    a = base.algorithm
    base = dataclasses.replace(base, algorithm=dataclasses.replace(a, ppo=dataclasses.replace(a.ppo, mini_epochs=4,
                                                                                               learning_rate=1e-4)))
    env = make_train_env(base, [tcfg])  # one env for every combination (the runner resets it)
    combos = [(f, s) for f in ("resnet18", "cnn", "vit") for s in ("dagger+rl", "dagger", "rl")]
    combos += [("wm", "dagger"), ("wm", "rl")]  # the world-model student's default is the run tests'
    fell = []
    for features, signal in combos:
        cfg = dataclasses.replace(base, features=features, wm_config=base.wm_config if features == "wm" else None,
                                  algorithm=dataclasses.replace(base.algorithm, signal=signal))
        cfg = resolve_config(cfg, [tcfg])
        seed_everything(0)
        wm = WorldModel(cfg.wm_config) if features == "wm" else None
        alg = StudentDistillation(build_policy(cfg), wm, TeacherEnsemble([teacher]), cfg.algorithm, env.num_envs,
                                  env.device)
        alg.iteration = cfg.algorithm.rl.warmup + cfg.algorithm.rl.ramp + 1  # past the c_RL ramp: every term runs
        runner = OnPolicyRunner(env, alg, RunnerConfig(num_iterations=alg.iteration + 1, progress_bar=False))
        probe = UpdateProbe(alg)
        policy0 = snapshot(alg.policy)
        (row,) = runner.learn(alg.iteration + 1)
        where = f"{features} / {signal}"
        assert all(math.isfinite(v) for v in row.values()), (where, row)
        # it learnt: the weights moved and the loss of the update's own batch fell (signal rl: its critic's loss;
        # PPO's clipped surrogate of a 153-dim Gaussian of sigma 0.055 leaves the clip range on every sample after any
        # step, clip fraction 1.0 on all four encoders, and then rises from 0 to ~0.3: no measure of learning)
        assert largest_change(alg.policy, policy0) > 0, where
        key = "critic_loss" if signal == "rl" else "loss"
        (before,), (after,) = probe.parts_before, probe.parts_after
        fell.append((where, key, before[key], after[key]))
        assert (row["loss/c_rl"] > 0) == (signal != "dagger"), where
        assert ("loss/ppo_loss" in row) == (signal != "dagger"), where
        if signal == "rl":
            assert row["loss/pcg/teacher_frac"] == 0.0 and row["loss/latent_loss"] == 0.0, where
        assert isinstance(alg.policy, DirectStudentPolicy) == (features != "wm"), where
    assert all(after < before for _, _, before, after in fell), fell  # measured: 0.43-0.88x (rl: critic), 0.33-0.70x


def test_a_direct_student_refuses_world_model_settings():
    cfg = StudentRunConfig.from_preset("tiny", features="cnn", world_model="/some/wm_run")
    with pytest.raises(UserError, match="no world model"):
        resolve_config(cfg, [_teacher_config()])
    with pytest.raises(ValueError, match="features"):
        StudentRunConfig(features="alexnet")
    ok = resolve_config(StudentRunConfig.from_preset("tiny", features="vit"), [_teacher_config()])
    assert ok.wm_config is None and ok.policy.latent_dim == ok.encoder.vit_dim and ok.policy.pred_dim == 0
    assert resolve_config(ok, [_teacher_config()]) == ok  # idempotent


def _teacher_config():
    from dreamwarp.learn.runners.teacher import TeacherRunConfig

    return TeacherRunConfig.from_preset("tiny", object_name="box")
