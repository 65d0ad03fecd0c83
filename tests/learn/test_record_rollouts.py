# SPDX-License-Identifier: MIT
"""Recording HoiEnv rollouts for the world model: the file matches the env step by step (records, episode
flags, images, targets), a teacher checkpoint drives the actions, and train-wm / eval-wm run on a recording."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.data.clip import ClipError
from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.learn.rollouts.file import RolloutReader, RolloutWriter
from dreamwarp.learn.rollouts.record import (
    GROUPS,
    RolloutRecorder,
    record_teacher_rollouts,
)
from dreamwarp.learn.runners.checkpoint import (
    latest_checkpoint,
    save_checkpoint,
    save_config,
)
from dreamwarp.learn.runners.teacher import TeacherRunConfig
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig
from dreamwarp.models.wm_batch import fields_for
from dreamwarp.models.wm_config import WorldModelConfig
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig

NUM_ENVS, ROWS, CAP = 3, 20, 8  # episodes end after at most CAP - 1 control steps: several resets in ROWS rows



pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.slow]  # HoiEnv with the camera, recordings, train-wm


@pytest.fixture(scope="module")
def env() -> HoiEnv:
    cfg = HoiEnvConfig(num_envs=NUM_ENVS, object_name="box", camera=True, groups=GROUPS, seed=3,
                       terminations=TerminationConfig(rollout_length=CAP), init=ReferenceInitConfig(rollout_length=CAP))
    return HoiEnv(cfg, load_clips(None).clips)


def _snapshot(env: HoiEnv, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """What the env shows now, read from the env itself (sim state views and the returned observation)."""
    s = env.sim.state
    return {"obj_state": torch.cat([s.obj_pos, s.obj_quat, s.obj_lin_vel, s.obj_ang_vel], -1).clone(),
            "image": obs["image"].clone(), "prop": torch.cat([obs["proprio"], obs["goal"]], -1).clone()}


def _record(env: HoiEnv, out, max_backlog: int | None = None) -> dict:
    """Record ROWS rows with zero actions + noise, spying on env.step: its actions, flags, rewards and the state."""
    steps: list[dict] = []
    original = env.step

    def spy(action, **kw):
        obs, reward, term, trunc, info = original(action, **kw)
        steps.append({"action": action.clone(), "reward": reward.clone(), "term": term.clone(), "trunc": trunc.clone(),
                      "snap": _snapshot(env, obs), "pitch": env.camera.jitter_pitch.clone()})
        return obs, reward, term, trunc, info

    env.step = spy
    try:
        obs = env.reset()
        dims = RolloutRecorder.dims(obs)
        writer = RolloutWriter(out, NUM_ENVS, dims["prop_dim"], env.num_actions, dims["image_shape"], ig_dim=dims["ig_dim"],
                               chunk_steps=6)  # chunks of 6: the staging ring wraps several times
        rec = RolloutRecorder(env, writer, None, action_noise=0.05, max_backlog=max_backlog, seed=1)
        first = _snapshot(env, obs)
        rec.start(obs)
        for _ in range(ROWS - 1):
            rec.step()
        summary = rec.finish()
    finally:
        del env.step
    return {"steps": steps, "first": first, "summary": summary}


def _expected_columns(run: dict, keep_terminal: bool) -> list[list[dict]]:
    """Each env's records from the spied steps: the reset, then per step [final (if kept)], the returned obs."""
    cols = []
    for n in range(NUM_ENVS):
        col = [{"kind": "first", "snap": {k: v[n] for k, v in run["first"].items()}}]
        for st in run["steps"]:
            done = bool(st["term"][n] | st["trunc"][n])
            snap = {k: v[n] for k, v in st["snap"].items()}
            if done:
                if keep_terminal:
                    col.append({"kind": "final", "terminal": bool(st["term"][n]), "action": st["action"][n].clamp(-1, 1),
                                "reward": st["reward"][n]})
                col.append({"kind": "first", "snap": snap})
            else:
                col.append({"kind": "step", "action": st["action"][n].clamp(-1, 1), "reward": st["reward"][n], "snap": snap})
        cols.append(col[:ROWS])
    return cols


@pytest.fixture(scope="module")
def recorded(env, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("rec") / "roll"
    run = _record(env, out)
    run["dir"] = out
    return run


def test_file_matches_the_wm_spec(recorded):
    reader = RolloutReader(recorded["dir"])
    assert reader.spec == fields_for(WorldModelConfig())  # prop 1195, action 153, image [2, 32, 32], IG 156
    assert reader.steps == ROWS and reader.num_envs == NUM_ENVS
    data = reader.load()
    assert data["image"].dtype == torch.uint8 and data["is_first"].dtype == torch.bool
    assert data["prop"].shape == (ROWS, NUM_ENVS, 1195) and data["obj_state"].shape == (ROWS, NUM_ENVS, 13)
    assert set(data["obj_contact"].unique().tolist()) <= {0.0, 1.0}
    meta = reader.header["meta"]
    assert meta["control_steps"] == ROWS - 1 and meta["rows"] == ROWS  # the recorder's summary is in the header


def test_records_follow_the_env_step_by_step(recorded):
    data = RolloutReader(recorded["dir"]).load()
    cols = _expected_columns(recorded, keep_terminal=True)
    ended = sum(int((s["term"] | s["trunc"]).sum()) for s in recorded["steps"])
    assert ended >= NUM_ENVS  # the episode cap forces resets
    assert recorded["summary"]["episodes_ended"] == ended and recorded["summary"]["dropped_terminal_records"] == 0
    finals = 0
    for n, col in enumerate(cols):
        for t, want in enumerate(col):
            where = f"env {n} row {t} ({want['kind']})"
            assert bool(data["is_first"][t, n]) == (want["kind"] == "first"), where
            assert bool(data["is_terminal"][t, n]) == want.get("terminal", False), where
            if want["kind"] == "first":
                assert float(data["reward"][t, n]) == 0.0 and not data["prev_action"][t, n].any(), where
            else:  # the action and the reward that led to this observation (Dreamer's arrival order)
                torch.testing.assert_close(data["prev_action"][t, n], want["action"], msg=where)
                torch.testing.assert_close(data["reward"][t, n], want["reward"], msg=where)
            if want["kind"] == "final":
                finals += 1
                continue
            snap = want["snap"]
            torch.testing.assert_close(data["obj_state"][t, n], snap["obj_state"], msg=where)  # the env's object pose
            torch.testing.assert_close(data["prop"][t, n], snap["prop"], msg=where)
            want_img = (snap["image"] * 255).round().clamp(0, 255).to(torch.uint8)
            assert torch.equal(data["image"][t, n], want_img), where
    assert finals > 0
    # a kept final observation is the pre-reset one, not a copy of the reset's (HoiEnv's render buffer is reused)
    for n in range(NUM_ENVS):
        for t in range(ROWS - 1):
            if data["is_first"][t + 1, n] and not data["is_first"][t, n]:
                assert not torch.equal(data["image"][t, n], data["image"][t + 1, n]), (n, t)
                assert not torch.equal(data["obj_state"][t, n], data["obj_state"][t + 1, n]), (n, t)
    # the box is in view of the pelvis camera at least somewhere, and the mask channel shows it
    assert data["image"][:, :, 1].float().sum() > 0
    env_masks = torch.stack([s["snap"]["image"][:, 1] for s in recorded["steps"]])
    assert env_masks.sum() > 0


def test_camera_jitter_changes_only_at_resets(recorded):
    """G.5: the pitch jitter is drawn per env; HoiEnv redraws it when that env resets, never in mid-episode."""
    prev = None
    for st in recorded["steps"]:
        if prev is not None:
            done = st["term"] | st["trunc"]
            assert torch.equal(st["pitch"][~done], prev[~done])
            assert not torch.equal(st["pitch"][done], prev[done]) or not done.any()
        prev = st["pitch"]


def test_terminal_records_beyond_the_backlog_are_skipped_and_counted(env, tmp_path):
    run = _record(env, tmp_path / "roll", max_backlog=0)  # no extra record allowed: every final observation is skipped
    data = RolloutReader(tmp_path / "roll").load()
    cols = _expected_columns(run, keep_terminal=False)
    assert run["summary"]["dropped_terminal_records"] == run["summary"]["episodes_ended"] > 0
    assert not data["is_terminal"].any()
    want_first = torch.tensor([[c["kind"] == "first" for c in col] for col in cols]).T
    assert torch.equal(data["is_first"], want_first)


def _fake_teacher(folder, bias: float) -> str:
    """A teacher checkpoint whose policy mean is the constant ``bias`` (zero weights)."""
    net = ActorCriticConfig(actor_hidden=(8,), critic_hidden=(8,))
    cfg = TeacherRunConfig(object_name="box", network=net)
    policy = ActorCritic(3198, HoiEnv.num_actions, net)
    with torch.no_grad():
        for p in policy.actor.parameters():
            p.zero_()
        policy.actor[-1].bias.fill_(bias)
    folder.mkdir(parents=True, exist_ok=True)
    save_config(folder, cfg)
    return str(save_checkpoint(folder / "model_000001.pt", {"algorithm": {"policy": policy.state_dict()}}))


def test_teacher_checkpoint_drives_the_actions(tmp_path):
    ckpt = _fake_teacher(tmp_path / "teacher", 0.3)
    terms = dataclasses.replace(TerminationConfig(), rollout_length=6)
    s = record_teacher_rollouts(ckpt, tmp_path / "roll", steps=8, num_envs=2, seed=2, action_noise=0.0, terminations=terms)
    data = RolloutReader(tmp_path / "roll").load()
    later = ~data["is_first"]
    assert later.any() and s["rows"] == 8
    assert torch.allclose(data["prev_action"][later], torch.full((int(later.sum()), 153), 0.3))
    meta = json.loads((tmp_path / "roll" / "header.json").read_text())["meta"]
    assert meta["policy"] == "teacher mean" and meta["object"] == "box" and meta["checkpoint"] == ckpt
    with pytest.raises(ClipError, match="trained on object 'box'"):
        record_teacher_rollouts(ckpt, tmp_path / "other", steps=2, num_envs=1, object_name="chair")


def test_cli_record_then_train_wm_and_eval_wm(tmp_path, capsys, tiny_teacher_run):
    """A trained (tiny) teacher checkpoint drives the recording, train-wm and eval-wm read it."""
    roll = tmp_path / "roll"
    ckpt = str(latest_checkpoint(tiny_teacher_run))
    assert main(["record-rollouts", ckpt, "--out", str(roll), "--steps", "16", "--num-envs", "3",
                 "--rollout-length", "10", "--noise", "0.1", "--chunk-steps", "8"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rows"] == 16
    meta = json.loads((roll / "header.json").read_text())["meta"]
    assert meta["checkpoint"] == ckpt and meta["object"] == "box" and meta["policy"] == "teacher mean"
    run = tmp_path / "wm"
    assert main(["train-wm", "--rollouts", str(roll), "--preset", "tiny", "--out", str(run), "--steps", "3",
                 "--log-every", "3", "--holdout-envs", "1"]) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["prop_dim"] == 1195 and cfg["action_dim"] == 153 and cfg["encoder"]["image_size"] == 32
    assert math.isfinite(json.loads((run / "eval.json").read_text())["obj_pos_err_cm_mean"])
    capsys.readouterr()
    assert main(["eval-wm", "--checkpoint", str(run), "--rollouts", str(roll), "--envs", "2:3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["steps"] > 0 and math.isfinite(res["obj_pos_err_cm_mean"]) and res["obj_pos_err_cm_mean"] > 0
    assert main(["record-rollouts", "--out", str(roll), "--steps", "4", "--object", "box"]) == 2  # no silent overwrite
    assert "already holds a rollout" in capsys.readouterr().err
