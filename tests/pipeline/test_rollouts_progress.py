# SPDX-License-Identifier: MIT
"""The pipeline's recording stage shows the progress bar of the other stages: it names the stage, counts the
control steps up to the total and shows the ETA (tqdm read on a fake clock: each control step takes 2 s)."""

from __future__ import annotations

import re
import types

import pytest
import torch
import tqdm.std

from dreamwarp.env.hoi_env import HoiEnv
from dreamwarp.learn.rollouts.record import RolloutRecorder
from dreamwarp.learn.runners.checkpoint import save_checkpoint, save_config
from dreamwarp.learn.runners.teacher import TeacherRunConfig
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig
from dreamwarp.pipeline import PipelineConfig, get_preset
from dreamwarp.pipeline import stages as st

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.slow]  # HoiEnv with the camera

ROWS, STEP_S = 6, 2.0  # rows per env (the reset, then ROWS - 1 control steps); fake seconds per control step
BAR = re.compile(r"rollouts:\s+\d+%\|[^|]*\|\s*(\d+)/(\d+) \[(\d\d):(\d\d)<(\d\d):(\d\d)")


def _zero_teacher(folder) -> str:
    """A box teacher checkpoint whose policy mean is 0 (zero weights)."""
    net = ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,))
    policy = ActorCritic(3198, HoiEnv.num_actions, net)
    with torch.no_grad():
        for p in policy.actor.parameters():
            p.zero_()
    folder.mkdir(parents=True, exist_ok=True)
    save_config(folder, TeacherRunConfig(object_name="box", network=net))
    return str(save_checkpoint(folder / "model_000001.pt", {"algorithm": {"policy": policy.state_dict()}}))


@pytest.fixture
def fake_clock(monkeypatch) -> list[float]:
    """tqdm's clock, advanced only by the recorder's control steps (STEP_S each)."""
    now = [1000.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: now[0])
    step = RolloutRecorder.step

    def timed_step(self):
        now[0] += STEP_S
        return step(self)

    monkeypatch.setattr(RolloutRecorder, "step", timed_step)
    return now


def _ctx(tmp_path, progress: bool) -> st.PipelineContext:
    preset = get_preset("tiny").replace(record_envs=2, record_steps=ROWS)
    teacher = types.SimpleNamespace(checkpoint=_zero_teacher(tmp_path / "teacher"))
    return st.PipelineContext(tmp_path, PipelineConfig(object_name="box"), preset, {"teacher": teacher}, progress=progress)


def test_the_recording_stage_shows_its_progress_with_an_eta(tmp_path, fake_clock, capsys):
    out = st.rollouts_stage(_ctx(tmp_path, progress=True), False, None)
    assert out.env_steps == ROWS * 2 and out.metrics["control_steps"] == ROWS - 1
    err = capsys.readouterr().err
    bars = [tuple(int(g) for g in m.groups()) for m in BAR.finditer(err)]
    assert bars, f"no 'rollouts' bar on stderr: {err!r}"
    counts = [b[0] for b in bars]
    assert all(b[1] == ROWS - 1 for b in bars)  # the total: control steps
    assert counts == sorted(counts) and counts[-1] == ROWS - 1 and len(set(counts)) >= 3
    for n, _, em, es, rm, rs in bars:  # elapsed and remaining from the fake clock: n steps done, ROWS - 1 - n to go
        assert em * 60 + es == pytest.approx(n * STEP_S, abs=1)
        if n > 0:
            assert rm * 60 + rs == pytest.approx((ROWS - 1 - n) * STEP_S, abs=1)

