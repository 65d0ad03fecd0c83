# SPDX-License-Identifier: MIT
"""Issue 25, "no lost work and no dead ends", through the command line as a user runs it (``main()`` in this
process): Ctrl-C in train-wm saves and resumes, outputs are checked by writing before the work, a run that never
saved is not a run, a resume below the current step trains nothing and changes nothing, a truncated rollout chunk is
named before anything is written. Each case is a row of docs/errors.md (test_errors_table checks they agree)."""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the CLI helpers of test_cli_errors (import-mode=importlib)
from test_cli_errors import assert_user_error, dreamwarp  # noqa: E402, F401 - dreamwarp is a fixture

from dreamwarp.learn.rollouts.synthetic import write_synthetic_rollouts  # noqa: E402
from dreamwarp.learn.world_model.run import load_world_model  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory) -> Path:
    """The smallest rollouts the tiny world model trains on (2 envs x 10 steps, 16 px images)."""
    return write_synthetic_rollouts(tmp_path_factory.mktemp("roll") / "roll", steps=10, num_envs=2, prop_dim=12,
                                    action_dim=4, image_shape=(2, 16, 16), ig_dim=6)


def _wm(rollouts: Path, out: Path, *extra: str) -> list[str]:
    return ["train-wm", "--rollouts", str(rollouts), "--out", str(out), "--preset", "tiny", *extra]


def _signal_at_step(monkeypatch, at: int, sig: int = signal.SIGINT) -> None:
    """WMTrainer.train_step sends ``sig`` to this process in its ``at``-th call (counted from 1)."""
    from dreamwarp.learn.world_model.trainer import WMTrainer

    step, calls = WMTrainer.train_step, []

    def signalling(self, batch):
        calls.append(1)
        out = step(self, batch)
        if len(calls) == at:
            os.kill(os.getpid(), sig)
        return out

    monkeypatch.setattr(WMTrainer, "train_step", signalling)


# ------------------------------------------------------------------ train-wm: Ctrl-C saves, --resume continues
@pytest.mark.slow
def test_train_wm_ctrl_c_saves_and_resume_equals_an_uninterrupted_run(rollouts, tmp_path, monkeypatch, dreamwarp):
    full = dreamwarp(*_wm(rollouts, tmp_path / "full", "--steps", "4"))
    assert full.returncode == 0, full.stderr
    _signal_at_step(monkeypatch, 2)
    part = tmp_path / "part"
    stopped = dreamwarp(*_wm(rollouts, part, "--steps", "4"))
    assert stopped.returncode == 128 + signal.SIGINT, stopped.stderr
    last = stopped.stderr.strip().splitlines()[-1]
    assert last == f"SIGINT: stopped after step 2; saved {part / 'checkpoint.pt'}; continue with --resume", last
    assert not (part / "eval.json").exists() and not list(part.glob("*.tmp"))
    monkeypatch.undo()
    plain = dreamwarp(*_wm(rollouts, part, "--steps", "4"))  # a plain rerun is still refused: the run has a checkpoint
    assert_user_error(plain, "already holds a run", "--resume")
    resumed = dreamwarp("train-wm", "--rollouts", str(rollouts), "--out", str(part), "--steps", "4", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    a, ck_a = load_world_model(tmp_path / "full")
    b, ck_b = load_world_model(part)
    assert ck_a["step"] == ck_b["step"] == 4
    for (k, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(x, y), k  # the same batches, the same weights as the uninterrupted run


def test_train_wm_resume_below_the_current_step_changes_nothing(rollouts, tmp_path, dreamwarp):
    out = tmp_path / "run"
    assert dreamwarp(*_wm(rollouts, out, "--steps", "2")).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    proc = dreamwarp("train-wm", "--rollouts", str(rollouts), "--out", str(out), "--steps", "1", "--resume")
    assert_user_error(proc, "already at step 2", "--steps 1")
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_train_teacher_resume_below_the_current_iteration_changes_nothing(tmp_path, dreamwarp):
    from dreamwarp.learn.runners.checkpoint import save_checkpoint

    run = _fake_teacher_run(tmp_path / "run")
    save_checkpoint(run / "model_000005.pt", {"iteration": 5, "algorithm": {}, "rng": {}, "env": None, "runner": {}})
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    line = assert_user_error(dreamwarp("train-teacher", "--out", str(run), "--resume", "--iterations", "3"),
                             "already at iteration 5", "--iterations 3")
    assert "nothing to train" in line
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before  # config.json keeps its target


def test_a_folder_holding_only_an_unstarted_config_is_not_a_run(rollouts, tmp_path, dreamwarp):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text('{"preset": "tiny"}')  # left by a run that stopped before its first save
    (out / "notes.txt").write_text("mine")
    resume = dreamwarp("train-wm", "--rollouts", str(rollouts), "--out", str(out), "--resume")
    assert_user_error(resume, "no checkpoint.pt to resume from", "never saved", "without --resume")
    fresh = dreamwarp(*_wm(rollouts, out, "--steps", "1"))
    assert fresh.returncode == 0, fresh.stderr
    assert json.loads((out / "config.json").read_text())["prop_dim"] == 12  # the new run's config
    assert (out / "checkpoint.pt").is_file() and (out / "notes.txt").read_text() == "mine"


# ------------------------------------------------------------------ outputs checked by writing, before the work
@pytest.mark.parametrize("argv, shown", [
    (["replay", "--out", "/proc/dreamwarp-x/r.rrd"], "--out /proc/dreamwarp-x/r.rrd"),
    (["scene", "author", "--object", "box", "--out", "/proc/dreamwarp-x.usda"], "--out /proc/dreamwarp-x.usda"),
    (["data", "synth", "--out", "/proc/dreamwarp-x"], "--out /proc/dreamwarp-x"),
    (["train-wm", "--rollouts", "/proc", "--out", "/proc/dreamwarp-x"], "--out /proc/dreamwarp-x"),
])
def test_an_output_that_cannot_be_created_is_refused_before_the_work(argv, shown, dreamwarp):
    if not Path("/proc/self").is_dir():
        pytest.skip("needs Linux's /proc (a folder no one can create files in, root included)")
    line = assert_user_error(dreamwarp(*argv), shown, "not writable")
    assert ".partial" not in line and "probe" not in line  # the user's path, not a temporary one


def test_a_truncated_rollout_chunk_is_named_before_anything_is_written(tmp_path, dreamwarp):
    roll = write_synthetic_rollouts(tmp_path / "roll", steps=10, num_envs=2, prop_dim=12, action_dim=4,
                                    image_shape=(2, 16, 16), ig_dim=6, chunk_steps=4)
    chunk = sorted(p for p in roll.iterdir() if p.suffix == ".pt")[-1]
    chunk.write_bytes(chunk.read_bytes()[: chunk.stat().st_size // 2])
    out = tmp_path / "run"
    assert_user_error(dreamwarp(*_wm(roll, out, "--steps", "1")), str(chunk))
    assert not out.exists()


def _fake_teacher_run(folder: Path) -> Path:
    """A teacher run folder as train-teacher leaves it (config.json, model_000001.pt), for checks made before its
    checkpoint is read."""
    from dreamwarp.learn.runners.checkpoint import save_checkpoint, save_config
    from dreamwarp.learn.runners.teacher import TeacherRunConfig

    save_config(folder, TeacherRunConfig.from_preset("tiny", object_name="box"))
    save_checkpoint(folder / "model_000001.pt", {"iteration": 1})
    return folder


def test_eval_retarget_and_view_check_their_output_before_the_work(tmp_path, dreamwarp):
    if not Path("/proc/self").is_dir():
        pytest.skip("needs Linux's /proc (a folder no one can create files in, root included)")
    run = _fake_teacher_run(tmp_path / "teacher")
    assert_user_error(dreamwarp("eval", str(run), "--out", "/proc/dreamwarp-x"), "--out /proc/dreamwarp-x", "not writable")
    assert_user_error(dreamwarp("retarget", str(run), "--out", "/proc/dreamwarp-x"), "--out /proc/dreamwarp-x", "not writable")
    assert_user_error(dreamwarp("view", str(run), "--out", "/proc/dreamwarp-x.rrd"), "--out /proc/dreamwarp-x.rrd",
                      "not writable")
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "model_000001.pt"]  # no eval_* folder, nothing


# ------------------------------------------------------------------ messages: one plain line naming the file
def test_a_training_checkpoint_without_its_config_json_is_named_plainly(tmp_path, dreamwarp):
    import numpy as np

    from dreamwarp.learn.runners.checkpoint import save_checkpoint

    ckpt = save_checkpoint(tmp_path / "model_000001.pt", {"iteration": 1, "rng": np.random.get_state()})
    line = assert_user_error(dreamwarp("eval", str(ckpt)), str(ckpt), "needs its run's config.json beside it")
    assert "\x1b" not in line and "Weights only" not in line and "Unpickl" not in line
    other = tmp_path / "policy.pt"  # a torch file of another kind: not an exported teacher, said without torch's prose
    torch.save({"rng": np.random.get_state()}, other)
    line = assert_user_error(dreamwarp("eval", str(other)), str(other), "neither a teacher exported by `dreamwarp export`")
    assert "\x1b" not in line and "Weights only" not in line


def test_a_world_model_run_given_as_a_teacher_says_so(tmp_path, dreamwarp):
    from dreamwarp.models.wm_config import preset

    wm = tmp_path / "wm"
    wm.mkdir()
    preset("tiny").to_json(wm / "config.json")
    torch.save({"trainer": {}, "step": 0}, wm / "checkpoint.pt")
    for target in (wm, wm / "checkpoint.pt"):
        line = assert_user_error(dreamwarp("train-generalist", "--teacher", str(target), "--out", str(tmp_path / "g"),
                                           "--iterations", "1"), "--teacher", "is a world-model run")
        assert "unknown keys" not in line
    assert not (tmp_path / "g").exists()


def test_record_rollouts_into_an_existing_rollout_names_the_option(rollouts, tmp_path, dreamwarp):
    run = _fake_teacher_run(tmp_path / "teacher")
    header = (rollouts / "header.json").read_text()
    line = assert_user_error(dreamwarp("record-rollouts", str(run), "--out", str(rollouts), "--steps", "2"),
                             str(rollouts), "already holds a rollout", "--overwrite")
    assert "overwrite=True" not in line and (rollouts / "header.json").read_text() == header


def test_scene_check_of_an_invalid_stage_is_one_error_line_on_stderr(tmp_path, dreamwarp):
    bad = tmp_path / "empty.usda"
    bad.write_text("#usda 1.0\n")
    proc = dreamwarp("scene", "check", str(bad))
    line = assert_user_error(proc, "INVALID scene", str(bad), code=1)
    assert proc.stdout == "" and "humanoid" in line


def test_an_unknown_object_leaves_no_run_folder(tmp_path, dreamwarp):
    out = tmp_path / "run"
    assert_user_error(dreamwarp("train-teacher", "--object", "nope", "--out", str(out), "--iterations", "1"),
                      "'nope'", "box")
    assert not out.exists()


def test_num_envs_the_minibatch_cannot_divide_is_refused_before_the_env(tmp_path, monkeypatch, dreamwarp):
    from dreamwarp.env.hoi_env import HoiEnv

    def no_env(*a, **kw):
        raise AssertionError("the env was built before --num-envs was checked")

    monkeypatch.setattr(HoiEnv, "__init__", no_env)
    out = tmp_path / "run"
    assert_user_error(dreamwarp("train-teacher", "--object", "box", "--num-envs", "3", "--out", str(out)),
                      "--num-envs 3", "minibatch of 256", "32 steps x 3 envs = 96", "8, 16, 24")
    assert not out.exists()


def test_train_student_checks_num_envs_before_the_env(tmp_path, monkeypatch, dreamwarp):
    from dreamwarp.env.hoi_env import HoiEnv
    from dreamwarp.learn.runners.checkpoint import config_to_dict, save_checkpoint, save_config
    from dreamwarp.learn.runners.teacher import TeacherRunConfig, make_policy

    run = tmp_path / "teacher"  # a teacher run whose policy loads (untrained weights; no env is built)
    cfg = TeacherRunConfig.from_preset("tiny", object_name="box")
    save_config(run, cfg)
    save_checkpoint(run / "model_000001.pt", {"iteration": 1, "algorithm": {"policy": make_policy(cfg).state_dict()},
                                               "config": config_to_dict(cfg)})

    def no_env(*a, **kw):
        raise AssertionError("the env was built before --num-envs was checked")

    monkeypatch.setattr(HoiEnv, "__init__", no_env)
    out = tmp_path / "student"
    assert_user_error(dreamwarp("train-student", "--teacher", str(run), "--num-envs", "3", "--out", str(out)),
                      "--num-envs 3", "minibatch of 32", "16 steps x 3 envs = 48", "2, 4, 6")
    assert not out.exists()


def test_library_reasons_are_one_line_without_colour_and_never_cut_mid_word():
    from dreamwarp.errors import one_line
    from dreamwarp.learn.runners.checkpoint import CheckpointError
    from dreamwarp.learn.runners.run_settings import weights_of

    try:
        torch.nn.Linear(2, 3).load_state_dict(torch.nn.Linear(2, 4).state_dict())
    except RuntimeError as e:
        torch_error = e
    text = one_line(torch_error)
    assert "\n" not in text and "size mismatch for weight" in text  # torch puts the reason on its second line
    with pytest.raises(CheckpointError, match=r"x\.pt: does not fit .*size mismatch for weight") as caught:
        with weights_of("x.pt", "does not fit"):
            raise torch_error
    assert "\n" not in str(caught.value)
    long = "\x1b[1mWeights only load failed.\x1b[0m " + " ".join(f"word{i}" for i in range(200))
    cut = one_line(long, limit=100)
    assert "\x1b" not in cut and cut.endswith(" ...") and len(cut) <= 104
    assert long.replace("\x1b[1m", "").replace("\x1b[0m", "").startswith(cut[:-4])  # a prefix ...
    assert cut[:-4].split()[-1] in long.split() or cut[:-4].endswith(".")  # ... ending on a whole word or sentence


def test_metrics_hold_each_step_once_after_a_resume(rollouts, tmp_path, dreamwarp):
    out = tmp_path / "run"
    assert dreamwarp(*_wm(rollouts, out, "--steps", "2", "--log-every", "1")).returncode == 0
    with open(out / "metrics.jsonl", "a") as f:  # a line logged after the checkpoint by a run killed before it saved
        f.write(json.dumps({"step": 3, "loss": 1.0}) + "\n")
    proc = dreamwarp("train-wm", "--rollouts", str(rollouts), "--out", str(out), "--steps", "3", "--log-every", "1",
                     "--resume")
    assert proc.returncode == 0, proc.stderr
    steps = [json.loads(ln)["step"] for ln in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]


def test_policy_metrics_hold_each_iteration_once_after_a_fallback_resume(tmp_path):
    sys.path.insert(0, str(ROOT / "tests" / "learn"))
    from point_mass_env import PointMassEnv

    from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig
    from dreamwarp.learn.runners.checkpoint import checkpoint_path
    from dreamwarp.learn.runners.metrics_sink import read_metrics
    from dreamwarp.learn.runners.on_policy import OnPolicyRunner, RunnerConfig, seed_everything
    from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

    def runner() -> OnPolicyRunner:
        seed_everything(0)
        ppo = PPO(ActorCritic(6, 2, ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,))),
                  PPOConfig(horizon=4, minibatch_size=32, mini_epochs=1), 8)
        return OnPolicyRunner(PointMassEnv(8), ppo, RunnerConfig(save_interval=1, progress_bar=False, tensorboard=False),
                              log_dir=tmp_path / "run")

    runner().learn(3)
    newest = checkpoint_path(tmp_path / "run", 3)
    newest.write_bytes(newest.read_bytes()[:100])  # truncated: the resume falls back to iteration 2
    again = runner()
    again.resume(tmp_path / "run")
    assert again.iteration == 2
    again.learn(3)
    assert [m["iteration"] for m in read_metrics(tmp_path / "run")] == [1, 2, 3]


# ------------------------------------------------------------------ train-teacher / train-student find the assets
def test_train_teacher_and_student_find_the_assets_folder_next_to_the_data(tmp_path, monkeypatch, dreamwarp):
    import dreamwarp.learn.runners.student as student
    import dreamwarp.learn.runners.teacher as teacher
    from dreamwarp.errors import UserError
    from dreamwarp.learn.runners.checkpoint import save_config

    monkeypatch.delenv("DREAMWARP_ASSETS", raising=False)
    data, assets = tmp_path / "shared" / "data" / "omomo", tmp_path / "shared" / "assets"
    data.mkdir(parents=True)
    (assets / "objects").mkdir(parents=True)
    seen = []

    def started(cfg, out, **kw):  # the run's config as the verb resolved it; nothing is trained
        seen.append(cfg.assets)
        raise UserError("stopped before training")

    monkeypatch.setattr(teacher, "train_teacher", started)
    monkeypatch.setattr(student, "train_student", started)
    assert_user_error(dreamwarp("train-teacher", "--data", str(data), "--object", "box", "--out", str(tmp_path / "t")),
                      "stopped before training")
    run = tmp_path / "teacher_run"  # a teacher run folder as train-teacher leaves it (its checkpoint is not read here)
    save_config(run, teacher.TeacherRunConfig.from_preset("tiny", object_name="box"))
    (run / "model_000001.pt").write_bytes(b"")
    assert_user_error(dreamwarp("train-student", "--teacher", str(run), "--data", str(data), "--out", str(tmp_path / "s")),
                      "stopped before training")
    assert seen == [str(assets.absolute()), str(assets.absolute())]
    given = tmp_path / "mine"  # --assets given: that one
    (given / "objects").mkdir(parents=True)
    dreamwarp("train-teacher", "--data", str(data), "--assets", str(given), "--object", "box", "--out", str(tmp_path / "t"))
    assert seen[-1] == str(given.absolute())


# ------------------------------------------------------------------ the table of docs/errors.md
def test_errors_table_names_these_tests():
    """Every row of docs/errors.md names a test that exists (``tests/...py::name``), and every test of this module
    is a row of it, so the table and the tests stay one list."""
    import re

    text = (ROOT / "docs" / "errors.md").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("|") and "::" in ln]
    assert len(rows) >= 10, "docs/errors.md: no table rows"
    named = set()
    for row in rows:
        found = re.findall(r"`(tests/[\w/]+\.py)::(\w+)`", row.rsplit("|", 2)[-2])  # the last column
        assert found, row
        for rel, name in found:
            path = ROOT / rel
            assert path.is_file(), row
            assert re.search(rf"^def {name}\(", path.read_text(), re.M), f"{row}: no test {name} in {path}"
            named.add((rel, name))
    mine = {n for n in re.findall(r"^def (test_\w+)\(", Path(__file__).read_text(), re.M) if n != "test_errors_table_names_these_tests"}
    missing = mine - {n for p, n in named if p.endswith(Path(__file__).name)}
    assert not missing, f"tests of {Path(__file__).name} without a row in docs/errors.md: {sorted(missing)}"
