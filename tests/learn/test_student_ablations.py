# SPDX-License-Identifier: MIT
"""The student's ablation presets (train/presets.py): each builds on both bases and resolves to the
setting it names (heads, image channels, latent distillation, schedule, curriculum, world-model mode), and (slow)
each runs one training iteration of the tiny sizes through the real HoiEnv, the switch visible in its metrics."""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from dreamwarp.commands.presets import preset_rows, student_config, train_presets
from dreamwarp.errors import UserError
from dreamwarp.learn.runners import student as sr
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.student import (
    StudentRunConfig,
    resolve_config,
    train_student,
)
from dreamwarp.learn.runners.teacher import TeacherRunConfig

sys.path.insert(0, str(Path(__file__).parent))  # the test helpers beside this file (import-mode=importlib)
from update_probe import UpdateProbe, largest_change, snapshot  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

HEADS = ("reward", "privileged", "contact", "obj_state")
HEAD_DIMS = {"reward": 1, "privileged": 170, "contact": 1, "obj_state": 13}


def _heads(*on: str) -> Callable[[StudentRunConfig], None]:
    def check(c: StudentRunConfig) -> None:
        h = c.wm_config.heads
        assert tuple(n for n in HEADS if getattr(h, n)) == on
        assert c.policy.pred_dim == sum(HEAD_DIMS[n] for n in on)  # the student reads exactly these heads
    return check


# what each ablation must change in the resolved config (DreamMimic's own settings elsewhere)
EXPECT: dict[str, Callable[[StudentRunConfig], None]] = {
    "dreammimic": _heads(*HEADS),
    "rech-only": _heads(),
    "rech-reward": _heads("reward"),
    "rech-reward-priv": _heads("reward", "privileged"),
    "rech-reward-priv-contact": _heads("reward", "privileged", "contact"),
    "rech-obj": _heads("obj_state"),
    "heads-as-losses": lambda c: (c.wm_config.feature.heads is False and c.policy.pred_dim == 0) or pytest.fail(),
    "stoch-only": lambda c: (c.policy.latent_source == "stoch"
                             and c.policy.latent_dim == c.wm_config.stoch_flat) or pytest.fail(),
    "no-action-cond": lambda c: c.wm_config.rssm.action_conditioning is False or pytest.fail(),
    "no-recurrent": lambda c: c.wm_config.rssm.recurrent is False or pytest.fail(),
    "object-goal-only": lambda c: c.policy.goal_mode == "object_pose" or pytest.fail(),
    "depth-only": lambda c: (c.wm_config.encoder.seen_channels == (0,)
                             and c.wm_config.image_shape == (2, 32, 32)) or pytest.fail(),
    "segmentation-only": lambda c: c.wm_config.encoder.seen_channels == (1,) or pytest.fail(),
    "no-latent": lambda c: c.algorithm.latent.coef == 0.0 or pytest.fail(),
    "latent-h1": lambda c: (c.algorithm.latent.horizon, c.algorithm.latent.coef) == (1, 0.1) or pytest.fail(),
    "latent-sum": lambda c: (c.algorithm.latent.form, c.algorithm.latent.coef) == ("sum", 1.0) or pytest.fail(),
    "dreammimic-new-wm": lambda c: (c.world_model, c.wm_config.feature.predictions) == (None, "raw") or pytest.fail(),
    "anneal": lambda c: c.algorithm.pcg.mode == "anneal" or pytest.fail(),
    "fixed-ratio": lambda c: c.algorithm.pcg.mode == "fixed" or pytest.fail(),
    "psi-off": lambda c: (c.init.psi, c.init.student_only) == (1, True) or pytest.fail(),
    "psi-all-envs": lambda c: (c.init.psi, c.init.student_only) == (3, False) or pytest.fail(),
    "wm-frozen": lambda c: (c.wm_mode, c.algorithm.wm.train) == ("frozen", False) or pytest.fail(),
}
DREAMMIMIC = {"algorithm.latent.coef": 0.1, "algorithm.latent.horizon": 3, "algorithm.pcg.mode": "pcg", "init.psi": 3,
              "init.student_only": True, "wm_mode": "online", "policy.goal_mode": "full", "algorithm.latent.form": "mean",
              "init.hybrid_init_prob": 0.5}


def _get(cfg, dotted: str):
    for part in dotted.split("."):
        cfg = getattr(cfg, part)
    return cfg


def test_every_ablation_resolves_to_its_setting_on_both_bases(tmp_path):
    tp = train_presets()
    assert set(tp.ABLATIONS) == set(EXPECT)  # a new ablation comes with its check here
    box = [TeacherRunConfig(object_name="box")]
    wm_run = tmp_path / "wm"  # a train-wm run's config: the rows that warm-start need one on gpu-1k
    wm_run.mkdir()
    sr.new_world_model_config("default").to_json(wm_run / "config.json")
    for name in tp.ABLATIONS:
        for full, base in ((name, "gpu-1k"), (f"tiny/{name}", "tiny")):
            cfg = student_config(full, teachers=["/t/model_000001.pt"])
            ref = StudentRunConfig.from_preset(base)
            assert cfg.preset == full and cfg.num_envs == ref.num_envs  # the base's sizes: an override, not a copy
            warm = cfg.require_world_model
            if warm:
                cfg = dataclasses.replace(cfg, world_model=str(wm_run))
            resolved = resolve_config(cfg, box)
            EXPECT[name](resolved)
            assert resolve_config(resolved, box) == resolved  # idempotent (a resumed run's config)
            changed = set(tp.ABLATIONS[name].overrides)
            for key, value in DREAMMIMIC.items():  # everything else stays DreamMimic's
                if key not in changed:
                    assert _get(resolved, key) == value, (name, key)
            if "wm_overrides" not in changed and "policy.goal_mode" not in changed:
                plain = ref.__class__.from_preset(base, teachers=["t"], world_model=str(wm_run) if warm else None,
                                                  require_world_model=warm)
                assert resolved.wm_config == resolve_config(plain, box).wm_config, name
    # the command-line settings win over the preset's, and the result round-trips through config.json
    cfg = student_config("tiny/wm-frozen", teachers=["t"], wm_mode="online", num_envs=3)
    assert (cfg.wm_mode, cfg.algorithm.wm.train, cfg.num_envs) == ("online", True, 3)
    from dreamwarp.config_io import config_from_dict, config_to_dict

    full = resolve_config(student_config("tiny/depth-only", teachers=["t"]), box)
    assert config_from_dict(StudentRunConfig, json.loads(json.dumps(config_to_dict(full)))) == full
    # the table's rows: every ablation has one, the bases theirs
    rows = preset_rows()
    assert rows["no-latent"] == ("without multi-step latent distill.", "DAgger+RL")
    assert rows["student:gpu-1k"] == ("DreamMimic", "DAgger+RL (PCG)") and rows["teacher:gpu"][1] == "teacher"
    with pytest.raises(UserError, match="unknown student preset 'nope'"):
        student_config("nope")
    with pytest.raises(UserError, match="unknown base 'huge'"):
        student_config("huge/no-latent")


def test_wm_overrides_are_required_of_a_warm_started_world_model(tmp_path):
    """A head ablation cannot silently warm-start from a world model trained with every head."""
    folder = tmp_path / "wm"
    folder.mkdir()
    sr.new_world_model_config("tiny").to_json(folder / "config.json")
    cfg = dataclasses.replace(student_config("tiny/rech-only", teachers=["t"]), world_model=str(folder))
    with pytest.raises(UserError, match="heads.reward = True, the run asks False"):
        resolve_config(cfg, [TeacherRunConfig()])
    with pytest.raises(UserError, match="no field 'heads.rewrd'"):
        resolve_config(StudentRunConfig(teachers=["t"], wm_overrides={"heads.rewrd": False}), [TeacherRunConfig()])


# ------------------------------------------------------------------ one iteration each (slow)
@pytest.fixture(scope="module")
def env_cache():
    """HoiEnvs by their config, each with its first observation after a reset: the ablations that leave the env
    alone share one build, put back into a freshly built env's state before each case (any order, any subset)."""
    return {}


def _tiny_run(name: str, teacher: str) -> StudentRunConfig:
    """``tiny/name`` at 2 envs x 5 steps, one iteration; the world model updates within it (replay windows of 3)."""
    cfg = student_config(f"tiny/{name}", teachers=[teacher], num_envs=2, iterations=1, save_interval=1,
                         episode_length=12)
    a = cfg.algorithm
    alg = dataclasses.replace(a, ppo=dataclasses.replace(a.ppo, horizon=5, minibatch_size=10, mini_epochs=1),
                              rl=dataclasses.replace(a.rl, warmup=0, ramp=1), wm=dataclasses.replace(a.wm,
                                                                                                   warmup_env_steps=4))
    return dataclasses.replace(cfg, algorithm=alg, wm_overrides={**cfg.wm_overrides, "replay.length": 3})


@pytest.mark.slow
@pytest.mark.long  # minutes on 2 cores: not in the default run (pytest -m long)
@pytest.mark.parametrize("name", sorted(EXPECT))
def test_each_ablation_trains_one_iteration(name, tiny_teacher_run, env_cache, tmp_path, monkeypatch):
    build = sr.make_train_env

    def shared(cfg, teachers, *args, **kwargs):
        key = json.dumps([dataclasses.asdict(cfg.env_config(t, num_envs=n, seed_offset=k)) for k, (t, n) in
                          enumerate(zip(teachers, sr.split_envs(cfg.num_envs, len(teachers))))], default=str)
        if key not in env_cache:
            env = build(cfg, teachers, *args, **kwargs)
            env_cache[key] = env, {k: v.clone() for k, v in env.reset().items()}
        env, first = env_cache[key]  # stepped by the cases before this one, if any: back to as built
        env.restore_fresh_state()
        torch.testing.assert_close(env.reset(), first, rtol=1e-5, atol=1e-5)  # what a fresh build observes first
        env.restore_fresh_state()  # the run's own reset draws what a fresh env's first reset does
        return env

    monkeypatch.setattr(sr, "make_train_env", shared)
    seen = {}
    runner_cls = sr.BestCheckpointRunner

    def probed(env, alg, *args, **kwargs):  # the run's algorithm, probed before it learns
        seen.update(probe=UpdateProbe(alg), policy=snapshot(alg.policy), wm=snapshot(alg.wm.model))
        return runner_cls(env, alg, *args, **kwargs)

    monkeypatch.setattr(sr, "BestCheckpointRunner", probed)
    runner = train_student(_tiny_run(name, str(latest_checkpoint(tiny_teacher_run))), tmp_path / name)
    stats = runner.history[-1]
    assert runner.iteration == 1 and all(torch.isfinite(torch.tensor(v)) for v in stats.values())
    # it learnt: the policy's weights moved and the loss of the update's own batch fell
    (before,), (after,) = seen["probe"].before, seen["probe"].after
    assert largest_change(runner.alg.policy, seen["policy"]) > 0 and after < before, (before, after)
    EXPECT[name](runner.run_config)
    wm_terms = {k.removeprefix("loss/wm/") for k in stats if k.startswith("loss/wm/")}
    if name == "wm-frozen":
        assert stats.get("loss/wm/updates", 0) == 0 and largest_change(runner.alg.wm.model, seen["wm"]) == 0
        return
    assert stats["loss/wm/updates"] > 0  # the world model trained, with exactly its heads' losses
    assert largest_change(runner.alg.wm.model, seen["wm"]) > 0
    heads = runner.run_config.wm_config.heads
    assert {n for n in HEADS if n in wm_terms} == {n for n in HEADS if getattr(heads, n)}
    assert {"image", "prop"} <= wm_terms
    # no latent loss without its coefficient, nor when the RSSM ignores actions (both prior rollouts are the same)
    assert (stats["loss/latent_loss"] == 0.0) == (name in ("no-latent", "no-action-cond"))
    model = runner.alg.wm.model
    assert model.encoder.cnn.layers[0].in_channels == len(runner.run_config.wm_config.encoder.seen_channels)
    if name.startswith("psi"):
        env = runner.env
        assert (env.cfg.init.psi, env.cfg.init.student_only) == (runner.run_config.init.psi,
                                                                 runner.run_config.init.student_only)


def test_train_student_takes_the_presets(tmp_path, capsys):
    from dreamwarp.cli import build_parser, main
    from dreamwarp.commands.train_student import run_config

    args = build_parser().parse_args(["train-student", "--out", str(tmp_path / "r"), "--preset", "tiny/no-latent",
                                      "--schedule", "fixed", "--num-envs", "3"])
    cfg = run_config(args)
    assert (cfg.preset, cfg.algorithm.latent.coef, cfg.algorithm.pcg.mode, cfg.num_envs) == ("tiny/no-latent", 0.0,
                                                                                             "fixed", 3)
    assert run_config(build_parser().parse_args(["train-student", "--out", "x", "--preset", "rech-only"])).num_envs == 1024
    with pytest.raises(SystemExit) as e:  # an argparse usage error: one line, exit 2
        main(["train-student", "--out", str(tmp_path / "r"), "--preset", "no-such"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "unknown preset 'no-such'" in err and "rech-only" in err


def test_every_baseline_preset_resolves_to_its_encoder_and_signal():
    """The direct visual students of Table I / II (and the encoder x signal combinations beside them): each preset is
    the student preset with ``features`` and ``algorithm.signal`` changed, no world model, and its paper row."""
    tp = train_presets()
    assert not set(tp.BASELINES) & set(tp.ABLATIONS)
    rows = preset_rows()
    box = [TeacherRunConfig(object_name="box")]
    paper = {("ResNet-18 + policy", "RL"), ("ResNet-18 + policy", "DAgger"), ("ResNet-18 + policy", "DAgger+RL"),
             ("Simple-CNN + policy", "DAgger+RL"), ("ViT + policy", "DAgger+RL"),
             ("ResNet-18 + policy", "DAgger+RL (naive annealing)")}
    assert paper <= {rows[n] for n in tp.BASELINES}  # every paper row of a direct student has a preset
    for name, preset in tp.BASELINES.items():
        enc, _, rest = name.partition("-")
        signal = {"rl": "rl", "dagger": "dagger", "dagger-rl": "dagger+rl", "dagger-rl-anneal": "dagger+rl"}[rest]
        for full, base in ((name, "gpu-1k"), (f"tiny/{name}", "tiny")):
            cfg = resolve_config(student_config(full, teachers=["/t/model_000001.pt"]), box)
            assert (cfg.features, cfg.algorithm.signal) == (enc, signal), name
            assert cfg.num_envs == StudentRunConfig.from_preset(base).num_envs
            assert cfg.algorithm.pcg.mode == ("anneal" if name.endswith("anneal") else "pcg")
        assert preset.kind == "baseline" and rows[name] == (preset.row, preset.distill)
