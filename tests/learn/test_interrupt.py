# SPDX-License-Identifier: MIT
"""Stopping cleanly: SIGTERM / SIGINT save after the current iteration and return, time-based
checkpoints replace each other, and a NaN reward term stops training with an error naming it."""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the toy env lives beside the tests (import-mode=importlib)
from point_mass_env import PointMassEnv  # noqa: E402

from dreamwarp.cli import main  # noqa: E402
from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig  # noqa: E402
from dreamwarp.learn.runners.checkpoint import checkpoints, load_checkpoint  # noqa: E402
from dreamwarp.learn.runners.on_policy import (  # noqa: E402
    NonFiniteError,
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.learn.runners.teacher import TeacherRunConfig  # noqa: E402
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig  # noqa: E402

NET = ActorCriticConfig(actor_hidden=(16,), critic_hidden=(16,))
H = 8


class SignallingEnv(PointMassEnv):
    """Sends ``signals`` to its own process at control step ``at`` (counted from 1), or puts a NaN into
    the ``distance`` reward term from step ``nan_at`` on."""

    def __init__(self, at: int | None = None, signals: tuple[int, ...] = (), nan_at: int | None = None) -> None:
        super().__init__(8, seed=0)
        self.at, self.signals, self.nan_at, self.count = at, signals, nan_at, 0

    def step(self, actions: torch.Tensor):
        out = super().step(actions)
        self.count += 1
        if self.count == self.at:
            for s in self.signals:
                os.kill(os.getpid(), s)
        if self.nan_at is not None and self.count >= self.nan_at:
            out[4]["reward_terms"]["distance"] = torch.full((8,), float("nan"))
        return out


def _runner(log_dir: Path | None, env: PointMassEnv | None = None, **cfg) -> OnPolicyRunner:
    seed_everything(0)
    ppo = PPO(ActorCritic(6, 2, NET), PPOConfig(horizon=H, minibatch_size=64, mini_epochs=1), 8)
    run_cfg = RunnerConfig(**{"save_interval": 100, "progress_bar": False, "tensorboard": False, **cfg})
    return OnPolicyRunner(env or PointMassEnv(8), ppo, run_cfg, log_dir=log_dir)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_saves_after_the_current_iteration_and_resumes_exactly(tmp_path, sig):
    before = signal.getsignal(sig)
    runner = _runner(tmp_path / "run", SignallingEnv(at=H + 3, signals=(sig,)))  # in iteration 2
    runner.learn(10)
    assert runner.interrupted == signal.Signals(sig).name and runner.iteration == 2
    assert [p.name for p in checkpoints(tmp_path / "run")] == ["model_000002.pt"] and runner.last_saved.name == "model_000002.pt"
    assert signal.getsignal(sig) == before  # handlers are put back
    resumed = _runner(None)
    resumed.resume(tmp_path / "run")
    resumed.learn(4)
    straight = _runner(None)
    straight.learn(4)
    for k, v in straight.alg.policy.state_dict().items():
        assert torch.equal(v, resumed.alg.policy.state_dict()[k]), k


def test_a_second_signal_stops_at_once(tmp_path):
    # the handler before the run is Python's own (KeyboardInterrupt), as in a command-line run; a pytest-xdist
    # worker ignores SIGINT, so the test puts Python's handler in place and restores the worker's afterwards
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        runner = _runner(tmp_path / "run", SignallingEnv(at=3, signals=(signal.SIGINT, signal.SIGINT)))
        with pytest.raises(KeyboardInterrupt):
            runner.learn(10)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert checkpoints(tmp_path / "run") == []


def test_time_based_checkpoints_replace_each_other(tmp_path):
    runner = _runner(tmp_path / "run", save_interval=3, save_every_s=0.0)  # the clock asks for a save every iteration
    runner.learn(5)
    # 1, 2: time-based, each replaced by the next save; 3: interval (kept); 4: time-based, replaced by 5 (the last)
    assert [p.name for p in checkpoints(tmp_path / "run")] == ["model_000003.pt", "model_000005.pt"]
    assert load_checkpoint(tmp_path / "run" / "model_000005.pt")["iteration"] == 5


def test_nan_reward_term_stops_training_naming_it(tmp_path):
    runner = _runner(tmp_path / "run", SignallingEnv(nan_at=H + 5), save_interval=1)
    with pytest.raises(NonFiniteError, match=r"iteration 2: reward term distance is NaN .*last checkpoint is .*model_000001.pt"):
        runner.learn(5)
    assert [p.name for p in checkpoints(tmp_path / "run")] == ["model_000001.pt"]


# ------------------------------------------------------------------ the command line on the real task
@pytest.fixture
def tiny_cli(monkeypatch):
    """train-teacher's presets shrunk to 2 envs x 4 steps."""
    import dreamwarp.learn.runners.teacher as teacher

    small = TeacherRunConfig.from_preset("tiny", object_name="box", num_envs=2, save_interval=100)
    small = dataclasses.replace(small, ppo=dataclasses.replace(small.ppo, horizon=4, minibatch_size=8, mini_epochs=1))
    monkeypatch.setattr(teacher.TeacherRunConfig, "from_preset", classmethod(
        lambda cls, preset, **kw: dataclasses.replace(small, **{k: v for k, v in kw.items() if v is not None})))


def test_cli_sigterm_saves_and_exits_143_then_overwrite_moves_the_run_aside(tmp_path, tiny_cli, monkeypatch, capsys):
    from dreamwarp.env.hoi_env import HoiEnv

    step, calls = HoiEnv.step, []

    def signalling_step(self, actions, **kw):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return step(self, actions, **kw)

    monkeypatch.setattr(HoiEnv, "step", signalling_step)
    out = tmp_path / "run"
    assert main(["train-teacher", "--object", "box", "--out", str(out), "--iterations", "50"]) == 128 + signal.SIGTERM
    err = capsys.readouterr().err
    assert f"SIGTERM: stopped after iteration 1; saved {out / 'model_000001.pt'}; continue with --resume" in err
    assert [p.name for p in checkpoints(out)] == ["model_000001.pt"]
    monkeypatch.setattr(HoiEnv, "step", step)
    assert main(["train-teacher", "--object", "box", "--out", str(out), "--iterations", "1", "--overwrite", "--seed", "3"]) == 0
    old = [p for p in tmp_path.iterdir() if p.name.startswith("run.old-")]
    assert len(old) == 1 and [p.name for p in checkpoints(old[0])] == ["model_000001.pt"]
    assert load_checkpoint(out / "model_000001.pt")["config"]["seed"] == 3
    assert load_checkpoint(old[0] / "model_000001.pt")["config"]["seed"] == 0


def test_cli_nan_reward_term_exits_1_naming_term_and_iteration(tmp_path, tiny_cli, monkeypatch, capsys):
    import dreamwarp.env.hoi_env as hoi_env

    reward = hoi_env.compute_reward

    def nan_reward(*args, **kw):
        total, terms = reward(*args, **kw)
        terms = dict(terms)
        terms["op"] = terms["op"] * float("nan")
        return total * float("nan"), terms

    monkeypatch.setattr(hoi_env, "compute_reward", nan_reward)
    out = tmp_path / "run"
    assert main(["train-teacher", "--object", "box", "--out", str(out), "--iterations", "3"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: training stopped in iteration 1: reward term op is NaN or infinite")
    assert checkpoints(out) == []
