# SPDX-License-Identifier: MIT
"""``dreamwarp export --with-critic`` + ``train-teacher --init-from``: a run moves to a new machine through one export
file and goes on training where it stopped, tracking the run that never stopped."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.learn.algorithms.ppo import PPO
from dreamwarp.learn.runners.checkpoint import load_checkpoint
from dreamwarp.learn.runners.teacher import load_teacher, make_policy, train_teacher
from dreamwarp.learn.runners.teacher_export import export_teacher, read_exported_teacher
from dreamwarp.learn.runners.teacher_init import apply_init, init_config

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.slow]

SPLIT, TOTAL = 4, 8  # the export is taken at iteration SPLIT; every run trains to TOTAL


def _config(tiny_teacher_config):
    cfg = tiny_teacher_config("box", iterations=TOTAL)
    return dataclasses.replace(cfg, num_envs=4, save_interval=SPLIT,
                               ppo=dataclasses.replace(cfg.ppo, horizon=8, minibatch_size=16, mini_epochs=2))


def _continue_on_the_same_data(cfg, split, export, out, *, fresh_adam: bool):
    """Continue from ``export`` to TOTAL with the env's episodes and random streams of the checkpoint ``split`` (the data
    the original run saw next), so that only what the export holds, and Adam's state where it lacks it, can differ."""
    from dreamwarp.learn.algorithms.ppo import make_adam
    from dreamwarp.learn.runners.on_policy import OnPolicyRunner, seed_everything
    from dreamwarp.learn.runners.run_settings import runner_config
    from dreamwarp.learn.runners.teacher import make_env

    seed_everything(cfg.seed)
    policy = make_policy(cfg)
    env = make_env(cfg)
    alg = PPO(policy, dataclasses.replace(cfg.ppo, actor_group="teacher"), env.num_envs, env.device)
    runner = OnPolicyRunner(env, alg, runner_config(cfg), log_dir=out, run_config=cfg)
    runner.load(split)  # env state + RNG at SPLIT (and the checkpoint's weights, replaced next)
    if fresh_adam:
        alg.optimizer = make_adam(policy.parameters(), alg.cfg, "cpu")
    apply_init(alg, export)
    runner.learn(TOTAL)
    return out


@pytest.fixture(scope="module")
def runs(tiny_teacher_config, tmp_path_factory):
    """The run that never stopped (A, to TOTAL), its continuation exports at SPLIT (policy + critic: b.pt; + Adam: c.pt;
    + Adam in float16 / bfloat16: d.pt), and the runs continued from them on the data A saw next (B: fresh Adam,
    C: Adam's state, D: both rounded)."""
    root = tmp_path_factory.mktemp("teacher_init")
    cfg = _config(tiny_teacher_config)
    train_teacher(cfg, root / "A")
    split = root / "A" / f"model_{SPLIT:06d}.pt"
    exp_b, exp_c, exp_d = root / "b.pt", root / "c.pt", root / "d.pt"
    export_teacher(split, exp_b, with_critic=True, weights_dtype="float32")
    export_teacher(split, exp_c, with_optimizer=True, weights_dtype="float32")
    export_teacher(split, exp_d, with_optimizer=True, weights_dtype="float16")  # what a lease brings back
    for name, exp in (("B", exp_b), ("C", exp_c), ("D", exp_d)):
        _continue_on_the_same_data(init_config(exp, {}), split, exp, root / name, fresh_adam=name == "B")
    return root, split, exp_b, exp_c


def _weights(path) -> torch.Tensor:
    """[P] every actor and critic parameter of a checkpoint, flattened (normaliser statistics left out)."""
    state = load_checkpoint(path, map_location="cpu")["algorithm"]["policy"]
    return torch.cat([v.flatten().float() for k, v in sorted(state.items()) if k.startswith(("actor.", "critic."))])


def test_export_holds_the_critic_iteration_and_optionally_adam(runs):
    root, split, exp_b, exp_c = runs
    b, c = read_exported_teacher(exp_b), read_exported_teacher(exp_c)
    assert b["iteration"] == c["iteration"] == SPLIT
    assert "optimizer" not in b and "optimizer" in c
    saved = load_checkpoint(split, map_location="cpu")["algorithm"]["policy"]
    assert set(b["critic"]) == {k for k in saved if k.startswith(("critic.", "critic_normalizer."))} != set()
    full, _ = load_teacher(split)
    mine, _ = load_teacher(exp_b)  # the exported critic is loaded, not a zero one
    obs = torch.randn(16, full.obs_dim)
    with torch.no_grad():
        assert torch.equal(mine.value(obs), full.value(obs)) and torch.equal(mine.mu(obs), full.mu(obs))


def test_init_restores_weights_normalisers_adam_and_iteration(runs, tiny_teacher_config):
    root, split, _, exp_c = runs
    cfg = init_config(exp_c, {})
    policy = make_policy(cfg)
    alg = PPO(policy, dataclasses.replace(cfg.ppo, actor_group="teacher"), cfg.num_envs, "cpu")
    assert apply_init(alg, exp_c) == SPLIT and alg.iteration == SPLIT
    saved = load_checkpoint(split, map_location="cpu")["algorithm"]
    for k, v in saved["policy"].items():
        assert torch.equal(policy.state_dict()[k], v), k
    mine, theirs = alg.optimizer.state_dict()["state"], saved["optimizer"]["state"]
    assert set(mine) == set(theirs)
    for i in theirs:
        assert torch.equal(mine[i]["exp_avg_sq"], theirs[i]["exp_avg_sq"])


def test_continued_runs_track_the_run_that_never_stopped(runs):
    """On the same data, the run continued with Adam's state in float32 (C) is the original (A); with its weights in
    float16 and Adam's moments in bfloat16 (D, what a lease brings back) it makes nearly the same update over
    SPLIT..TOTAL; with a fresh Adam (B) it makes a different one (Adam's first steps are ~lr x sign(g) for every
    weight) of the right order. Measured (tiny box teacher, 4 + 4 iterations, 16 Adam steps): see the comments."""
    root, split, _, _ = runs
    w0 = _weights(split)
    wa = _weights(root / "A" / f"model_{TOTAL:06d}.pt")
    da = wa - w0
    stats = {}
    for name in ("B", "C", "D"):
        wb = _weights(root / name / f"model_{TOTAL:06d}.pt")
        stats[name] = (float(torch.nn.functional.cosine_similarity(da, wb - w0, dim=0)), float((wb - wa).norm() / da.norm()))
    print(stats)
    assert stats["C"][1] < 1e-4, stats  # measured: cosine 1.000, distance ratio 0.0
    assert stats["D"][0] > 0.98 and stats["D"][1] < 0.2, stats  # measured: cosine 0.999, ratio 0.043
    # measured: cosine 0.43, ratio 1.22 (Adam rebuilt: a fresh optimiser's 16 steps are not a warmed one's)
    assert stats["B"][0] > 0.1 and stats["B"][1] < 2.5, stats


def test_cli_export_and_init_from(runs, tmp_path, capsys):
    root, split, exp_b, _ = runs
    out = tmp_path / "cont.pt"
    assert main(["export", str(split), "--out", str(out), "--with-critic", "--json"]) == 0
    assert read_exported_teacher(out)["iteration"] == SPLIT
    capsys.readouterr()
    # flags a resume could not change are refused, naming the flag, before anything is written
    assert main(["train-teacher", "--init-from", str(out), "--out", str(tmp_path / "x"), "--num-envs", "2"]) == 2
    err = capsys.readouterr().err
    assert "--num-envs" in err and err.count("\n") == 1 and not (tmp_path / "x").exists()
    assert main(["train-teacher", "--init-from", str(out), "--out", str(tmp_path / "x"), "--resume"]) == 2
    assert "give one" in capsys.readouterr().err
    assert main(["train-teacher", "--init-from", str(out), "--out", str(tmp_path / "x"), "--iterations", str(SPLIT)]) == 2
    assert f"at iteration {SPLIT}" in capsys.readouterr().err and not (tmp_path / "x").exists()
    plain = tmp_path / "plain.pt"
    assert main(["export", str(split), "--out", str(plain)]) == 0
    capsys.readouterr()
    assert main(["train-teacher", "--init-from", str(plain), "--out", str(tmp_path / "x")]) == 2
    assert "--with-critic" in capsys.readouterr().err
    # a settable flag goes through: one more iteration on top of the export, logged as iteration SPLIT + 1
    y = tmp_path / "y"
    assert main(["train-teacher", "--init-from", str(out), "--out", str(y), "--iterations", str(SPLIT + 1)]) == 0
    assert (y / f"model_{SPLIT + 1:06d}.pt").is_file()
    assert [json.loads(line)["iteration"] for line in (y / "metrics.jsonl").read_text().splitlines()] == [SPLIT + 1]
    assert json.loads((y / "config.json").read_text())["iterations"] == SPLIT + 1
