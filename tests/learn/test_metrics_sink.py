# SPDX-License-Identifier: MIT
"""The logging sink: metrics.jsonl and TensorBoard events with the same scalars; without the tensorboard
package metrics.jsonl only, after one warning; the policy runner logs every iteration through it."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the toy env lives beside the tests (import-mode=importlib)
from point_mass_env import PointMassEnv  # noqa: E402

import dreamwarp.learn.runners.metrics_sink as ms  # noqa: E402
from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig  # noqa: E402
from dreamwarp.learn.runners.on_policy import (  # noqa: E402
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig  # noqa: E402


def _events(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_jsonl_and_tensorboard_hold_the_same_scalars(tmp_path):
    pytest.importorskip("tensorboard")
    with ms.MetricsSink(tmp_path / "run", step_key="step") as sink:
        sink.log(3, {"loss": 0.5, "kl": 2})
        sink.log(6, {"loss": 0.25, "kl": 1})
    lines = ms.read_metrics(tmp_path / "run")
    assert lines == [{"step": 3, "loss": 0.5, "kl": 2.0}, {"step": 6, "loss": 0.25, "kl": 1.0}]
    assert _events(tmp_path / "run") == {"loss": [(3, 0.5), (6, 0.25)], "kl": [(3, 2.0), (6, 1.0)]}
    # a second sink (a resumed run) appends
    with ms.MetricsSink(tmp_path / "run", tensorboard=False) as sink:
        sink.log(9, {"loss": float("nan")})
    last = json.loads((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()[-1])
    assert last["step"] == 9 and last["loss"] != last["loss"]


def test_without_tensorboard_only_jsonl_and_one_warning(tmp_path, monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import raises ImportError, as without the package
    monkeypatch.setattr(ms, "_warned_no_tensorboard", False)
    with caplog.at_level(logging.WARNING, logger="dreamwarp.learn.runners.metrics_sink"):
        for name in ("a", "b"):
            with ms.MetricsSink(tmp_path / name) as sink:
                sink.log(1, {"x": 1.0})
                sink.log(2, {"x": 2.0})
    warnings = [r for r in caplog.records if "TensorBoard events are not written" in r.getMessage()]
    assert len(warnings) == 1 and "metrics.jsonl" in warnings[0].getMessage()
    for name in ("a", "b"):
        assert sorted(p.name for p in (tmp_path / name).iterdir()) == ["metrics.jsonl"]
        assert [m["x"] for m in ms.read_metrics(tmp_path / name)] == [1.0, 2.0]


def test_the_runner_logs_each_iteration_to_both(tmp_path, one_torch_thread):
    pytest.importorskip("tensorboard")
    seed_everything(0)
    net = ActorCriticConfig(actor_hidden=(16,), critic_hidden=(16,))
    ppo = PPO(ActorCritic(6, 2, net), PPOConfig(horizon=8, minibatch_size=64, mini_epochs=1), 8)
    runner = OnPolicyRunner(PointMassEnv(8), ppo, RunnerConfig(save_interval=100, progress_bar=False), log_dir=tmp_path / "run")
    history = runner.learn(3)
    lines = ms.read_metrics(tmp_path / "run")
    assert [m["iteration"] for m in lines] == [1, 2, 3]
    for line, stats in zip(lines, history):
        assert line == {"iteration": line["iteration"], **stats}
    events = _events(tmp_path / "run")
    assert [s for s, _ in events["reward/mean_step"]] == [1, 2, 3]
    assert [v for _, v in events["reward/mean_step"]] == pytest.approx([h["reward/mean_step"] for h in history], rel=1e-6)
    # tensorboard=False: the runner still writes metrics.jsonl, no events
    seed_everything(0)
    ppo = PPO(ActorCritic(6, 2, net), PPOConfig(horizon=8, minibatch_size=64, mini_epochs=1), 8)
    OnPolicyRunner(PointMassEnv(8), ppo, RunnerConfig(save_interval=100, progress_bar=False, tensorboard=False),
                   log_dir=tmp_path / "quiet").learn(1)
    assert not list((tmp_path / "quiet").glob("events.out.tfevents*")) and len(ms.read_metrics(tmp_path / "quiet")) == 1
