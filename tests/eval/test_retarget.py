# SPDX-License-Identifier: MIT
"""The teacher-corrected reference (dreamwarp.learn.runners.retarget, ``dreamwarp retarget``) against an independent
evaluation rollout of the same checkpoint: the written clips load and validate, their frames are the simulator's
states, their labels follow the contact rule, and only completed (or long enough, with ``min_fraction``) clips
are kept. The tiny teacher (one PPO iteration) fails near frame 30 of the embedded box clips, so short cuts of
them give all three cases: completed, kept truncated, dropped."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamwarp.assets import kinematics as K
from dreamwarp.cli import main
from dreamwarp.data.dataset import load_clips
from dreamwarp.data.motion_library import MotionLibrary
from dreamwarp.learn.runners.retarget import (
    REPORT_NAME,
    RolloutRecorder,
    retarget_checkpoint,
    retarget_contact_labels,
    write_retarget,
)
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.teacher import load_teacher, make_env, select_clips
from dreamwarp.rotations import quat_angle, quat_conjugate, quat_mul
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig

CUTS = {"sub0_box_000": 12, "sub0_box_001": 48, "sub0_box_002": 80}  # frames of each short source clip
MIN_FRACTION = 0.45  # keeps a 48-frame clip failing near frame 30 (0.6), drops an 80-frame one (0.4)
FEET = (3, 4, 7, 8)  # L_Ankle, L_Toe, R_Ankle, R_Toe


def test_contact_label_rule():
    """-1 stays -1 whatever the simulation did; otherwise the simulated object contact decides (1 / 0)."""
    source = torch.tensor([-1.0, -1.0, 0.0, 0.0, 1.0, 1.0])
    touch = torch.tensor([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    assert torch.equal(retarget_contact_labels(source, touch), torch.tensor([-1.0, -1.0, 1.0, 0.0, 1.0, 0.0]))


@pytest.fixture(scope="module")
def short_data(tmp_path_factory) -> Path:
    """The first frames of three embedded box clips, as clip files."""
    d = tmp_path_factory.mktemp("short_clips")
    for clip in load_clips().clips:
        if clip.name in CUTS:
            n = CUTS[clip.name]
            sliced = {f.name: getattr(clip, f.name)[:n] for f in dataclasses.fields(clip)
                      if isinstance(getattr(clip, f.name), torch.Tensor)}
            dataclasses.replace(clip, **sliced).save(d / f"{clip.name}.pt")
    return d


@pytest.fixture(scope="module")
def retargeted(tiny_teacher_run, short_data, tmp_path_factory):
    ckpt = latest_checkpoint(tiny_teacher_run)
    result = retarget_checkpoint(ckpt, data=str(short_data), min_fraction=MIN_FRACTION)
    out = write_retarget(result, tmp_path_factory.mktemp("retarget") / "out")
    return ckpt, result, out


def _snapshot(env) -> dict[str, torch.Tensor]:
    s, c = env.sim.state, env.contacts
    return {"root_pos": s.root_pos.clone(), "root_quat": s.root_quat.clone(), "body_pos": s.body_pos.clone(),
            "body_quat": s.body_quat.clone(), "obj_pos": s.obj_pos.clone(), "obj_quat": s.obj_quat.clone(),
            "joint_q": s.joint_q.clone(), "touch_object": c.body_contact_object.clone(), "touch_any": c.body_contact_any.clone(),
            "obj_contact": c.object_contact[:, 0].clone()}


@pytest.fixture(scope="module")
def reference_rollout(retargeted, short_data):
    """The checkpoint evaluated as dreamwarp.eval.evaluate does (one env per clip from frame 0, mean actions,
    no reset, rollout length 1000), written here: per frame the simulator's state, per clip the failure step
    and the per-step key-body errors."""
    ckpt = retargeted[0]
    policy, cfg = load_teacher(ckpt)
    cfg = dataclasses.replace(cfg, data=str(short_data))
    clips = select_clips(cfg)
    m = len(clips)
    env = make_env(cfg, num_envs=m, init=ReferenceInitConfig(mode="start", psi=1), terminations=TerminationConfig(rollout_length=1000),
                   clips=clips)
    obs = env.set_clips(torch.arange(m))
    frames = [_snapshot(env)]
    failed_at: list[int | None] = [None] * m
    ended = [False] * m
    kb_err: list[list[float]] = [[] for _ in range(m)]
    with torch.no_grad():
        for k in range(1, max(c.num_frames for c in clips)):
            obs, _, term, trunc, info = env.step(policy.act(obs["teacher"], deterministic=True).mu, auto_reset=False)
            frames.append(_snapshot(env))
            for i in range(m):
                if not ended[i]:
                    kb_err[i].append(float(info["key_body_error"][i]))
                    if bool(term[i]):
                        failed_at[i] = k
                    ended[i] = bool(term[i] | trunc[i])
            if all(ended):
                break
    states = {key: torch.stack([f[key] for f in frames]) for key in frames[0]}  # [T, N, ...]
    return {"clips": clips, "states": states, "failed_at": failed_at, "kb_err": kb_err, "env": env, "policy": policy}


@pytest.mark.slow
def test_kept_clips_follow_the_completion_rule(retargeted, reference_rollout):
    _, _, out = retargeted
    ref = reference_rollout
    expected = {}
    for clip, fail in zip(ref["clips"], ref["failed_at"], strict=True):
        completed = fail is None or fail >= clip.num_frames - 1  # eval's rule: a failure at frame L - 1 completes
        n = clip.num_frames if completed else fail
        if completed or (n >= 2 and n >= MIN_FRACTION * clip.num_frames):
            expected[clip.name] = n
    loaded = {c.name: c for c in load_clips(out).clips}  # validated, plausibility included
    assert {k: c.num_frames for k, c in loaded.items()} == expected
    complete = [c.name for c, f in zip(ref["clips"], ref["failed_at"], strict=True) if f is None or f >= c.num_frames - 1]
    truncated = [k for k in expected if k not in complete]
    dropped = [c.name for c in ref["clips"] if c.name not in expected]
    assert complete and truncated and dropped, ("the tiny teacher should complete the 12-frame clip and fail near frame 30 "
                                                f"of the others: failures {ref['failed_at']}")
    assert sorted(p.name for p in out.iterdir()) == sorted([f"{k}.pt" for k in expected] + [REPORT_NAME])


@pytest.mark.slow
def test_frames_are_the_simulated_states(retargeted, reference_rollout):
    """Poses equal the independent rollout's simulator states at every kept frame; the DoF columns are the
    rotation vectors of the simulated local rotations (inv(q_parent) q_child of its body quaternions, scipy)."""
    _, _, out = retargeted
    ref = reference_rollout
    st = ref["states"]
    index = {c.name: i for i, c in enumerate(ref["clips"])}
    for clip in load_clips(out).clips:
        i, t = index[clip.name], clip.num_frames
        for key in ("root_pos", "body_pos", "obj_pos"):
            assert torch.allclose(getattr(clip, key), st[key][:t, i], atol=1e-5), (clip.name, key)
        for key in ("root_quat", "body_quat", "obj_quat"):
            assert torch.allclose(getattr(clip, key), st[key][:t, i], atol=1e-5), (clip.name, key)
        local = K.local_quat_from_body_quat(st["body_quat"][:t, i].double())  # [t, 51, 4]
        want = Rotation.from_quat(local.reshape(-1, 4).numpy()).as_rotvec()
        got = Rotation.from_rotvec(clip.dof_rotvec.reshape(-1, 3).double().numpy())
        assert (Rotation.from_rotvec(want).inv() * got).magnitude().max() < 1e-5, clip.name
        away = torch.from_numpy(want).norm(dim=-1) < math.pi - 1e-3
        assert (clip.dof_rotvec.reshape(-1, 3).double() - torch.from_numpy(want))[away].abs().max() < 1e-5


@pytest.mark.slow
def test_contact_labels_follow_the_simulated_object_contacts(retargeted, reference_rollout):
    _, _, out = retargeted
    ref = reference_rollout
    st = ref["states"]
    sources = {c.name: c for c in ref["clips"]}
    index = {c.name: i for i, c in enumerate(ref["clips"])}
    feet_on_ground = 0
    for clip in load_clips(out).clips:
        src, i, t = sources[clip.name], index[clip.name], clip.num_frames
        assert torch.equal(clip.contact[0], src.contact[0]) and clip.obj_contact[0] == src.obj_contact[0]  # the reset frame
        touch = st["touch_object"][1:t, i]
        want = torch.where(src.contact[1:t] == -1, torch.full_like(touch, -1.0), touch)
        assert torch.equal(clip.contact[1:], want), clip.name
        assert torch.equal(clip.contact == -1, src.contact[:t] == -1)  # every "must not touch" label kept, no new one
        assert torch.equal(clip.obj_contact[1:], st["obj_contact"][1:t, i])
        # touching the ground is no object contact: feet standing on it keep label 0
        ground = (st["touch_any"][1:t, i, list(FEET)] > 0.5) & (touch[:, list(FEET)] < 0.5) & (src.contact[1:t, list(FEET)] == 0)
        assert (clip.contact[1:, list(FEET)][ground] == 0).all()
        feet_on_ground += int(ground.sum())
    assert feet_on_ground > 0


@pytest.mark.slow
def test_report(retargeted, reference_rollout):
    """retarget.json: source, per-clip frames, success, failure and E_h as the evaluation computes it
    (mean over steps 1 .. steps - 1)."""
    ckpt, _, out = retargeted
    ref = reference_rollout
    report = json.loads((out / REPORT_NAME).read_text())
    assert report["checkpoint"] == str(Path(ckpt).resolve()) and Path(report["data"]) == Path(ref["clips"][0].source).parent
    assert report["min_fraction"] == MIN_FRACTION and report["object"] == "box"
    by_name = {r["name"]: r for r in report["clips"]}
    assert set(by_name) == set(CUTS)
    kept = {c.name: c.num_frames for c in load_clips(out).clips}
    for i, clip in enumerate(ref["clips"]):
        r, fail = by_name[clip.name], ref["failed_at"][i]
        assert r["source_frames"] == clip.num_frames and r["success"] == (fail is None) and r["failed_at"] == fail
        assert r["kept"] == (clip.name in kept) and r["frames_kept"] == kept.get(clip.name, 0)
        assert (r["failure"] is None) == (fail is None)
        steps = clip.num_frames - 1 if fail is None else fail
        assert r["steps"] == steps
        errs = ref["kb_err"][i][: steps - 1]  # the errors at progress 1 .. steps - 1
        assert r["e_h_cm"] == pytest.approx(100 * sum(errs) / len(errs), abs=1e-3)
    s = report["summary"]
    assert s["clips"] == 3 and s["kept"] == len(kept) and s["frames_kept"] == sum(kept.values())


@pytest.mark.slow
def test_recorder_reads_nothing_on_the_host(reference_rollout, no_host_sync):
    """Recording and failure bookkeeping of a few steps under the no-host-sync guard (the rollout's env put
    back on frame 0); only to_host copies, and its buffers hold the simulator's states of each step."""
    ref = reference_rollout
    env, policy = ref["env"], ref["policy"]
    recorder = RolloutRecorder(env, 4)
    obs = env.set_clips(torch.arange(env.num_envs))
    with torch.no_grad(), no_host_sync():
        recorder.record(0)
        seen = [_snapshot(env)]
        for k in range(1, 4):
            obs, _, term, trunc, info = env.step(policy.act(obs["teacher"], deterministic=True).mu, auto_reset=False)
            recorder.record(k)
            recorder.update(term, trunc, info)
            seen.append(_snapshot(env))
    rec = recorder.to_host()
    for key in ("root_pos", "root_quat", "body_pos", "body_quat", "obj_pos", "obj_quat", "joint_q"):
        assert torch.equal(rec[key], torch.stack([f[key] for f in seen])), key
    assert torch.equal(rec["body_object_contact"], torch.stack([f["touch_object"] for f in seen]))
    assert torch.equal(rec["obj_contact"], torch.stack([f["obj_contact"] for f in seen]))
    assert torch.equal(rec["failed_at"], torch.full((env.num_envs,), 5)) and (rec["reason"] == -1).all()  # no failure this early


@pytest.mark.slow
def test_retargeted_clips_feed_the_motion_library(retargeted, reference_rollout):
    """As --data: the motion library's hinge angles of a retargeted clip are the simulator's own (as rotations)."""
    _, _, out = retargeted
    ref = reference_rollout
    clips = load_clips(out).clips
    lib = MotionLibrary(clips, "cpu")
    index = {c.name: i for i, c in enumerate(ref["clips"])}
    for j, clip in enumerate(clips):
        t = clip.num_frames
        q_lib = K.local_quat_from_hinges(lib.data["joint_q"][j, :t])
        q_sim = K.local_quat_from_hinges(ref["states"]["joint_q"][:t, index[clip.name]])
        assert quat_angle(quat_mul(quat_conjugate(q_sim), q_lib)).max() < 1e-4, clip.name


@pytest.mark.slow
def test_command_writes_the_folder_atomically(retargeted, tmp_path, monkeypatch, capsys):
    """The command (library call replaced by the computed result): files and summary line; a non-empty --out is refused."""
    import dreamwarp.learn.runners.retarget as rt

    ckpt, result, _ = retargeted
    seen = {}
    monkeypatch.setattr(rt, "retarget_checkpoint", lambda path, **kw: seen.update(path=path, **kw) or result)
    out = tmp_path / "rt"
    assert main(["retarget", str(ckpt), "--out", str(out), "--min-fraction", "0.5"]) == 0
    assert seen["min_fraction"] == 0.5 and seen["device"] == "cpu"
    assert "clips kept" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == sorted([f"{c.name}.pt" for c in result.clips] + [REPORT_NAME])
    assert not list(tmp_path.glob(".*partial*"))
    assert main(["retarget", str(ckpt), "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_out_is_a_file(tiny_teacher_run, tmp_path):
    """Through the real command line: --out naming a file is one error line, exit 2, nothing written."""
    f = tmp_path / "taken"
    f.write_text("x")
    proc = subprocess.run([sys.executable, "-m", "dreamwarp.cli", "retarget", str(tiny_teacher_run), "--out", str(f)],
                          check=False, capture_output=True, text=True, timeout=600, env={**os.environ, "CI": "1"})
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith("Warp CUDA warning")]
    assert len(lines) == 1 and lines[0].startswith("error:") and str(f) in lines[0] and "is a file" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == "" and f.read_text() == "x"


@pytest.mark.slow
def test_command_compares_with_another_reference(retargeted, short_data, tmp_path, monkeypatch, capsys):
    """--compare DIR: the kept clips against an InterMimic-layout set of the same clips (here the MoCap moved by 5 cm,
    frame 0 blank), per clip distances against an independent calculation, compare.json written, the table printed."""
    import dreamwarp.learn.runners.retarget as rt
    from dreamwarp.assets.smplx import KEY_BODY_IDS
    from dreamwarp.data.clip import BODY_POS, CONTACT

    ckpt, result, _ = retargeted
    other = tmp_path / "intermimic"
    other.mkdir()
    shift = torch.tensor([0.0, 0.03, 0.04])
    for clip in load_clips(short_data).clips:
        raw = clip.to_tensor().clone()
        raw[:, BODY_POS] = (raw[:, BODY_POS].reshape(-1, 52, 3) + shift).reshape(raw.shape[0], -1)
        labels = raw[0, CONTACT].clone()
        raw[0] = 0.0
        raw[0, CONTACT] = labels
        torch.save(raw, str(other / f"{clip.name}.pt"))
    monkeypatch.setattr(rt, "retarget_checkpoint", lambda path, **kw: result)
    out = tmp_path / "rt"
    assert main(["retarget", str(ckpt), "--out", str(out), "--compare", str(other)]) == 0
    printed = capsys.readouterr().out
    doc = json.loads((out / "compare.json").read_text())
    assert [r["name"] for r in doc["clips"]] == [c.name for c in result.clips] and result.clips
    theirs = {c.name: c for c in load_clips(other).clips}
    ids = list(KEY_BODY_IDS)
    for row, ours in zip(doc["clips"], result.clips):
        n = ours.num_frames
        assert (row["frames"], row["first_frame"]) == (n - 1, 1)
        want = (ours.body_pos[1:n, ids] - theirs[ours.name].body_pos[: n - 1, ids]).norm(dim=-1).mean() * 100
        assert abs(row["key_body_cm"] - float(want)) < 1e-2
        assert abs(row["theirs_vs_mocap_cm"] - 5.0) < 1e-2  # the MoCap moved by 5 cm
        assert f"| {ours.name} | {n - 1} |" in printed
    assert (out / REPORT_NAME).is_file()
    empty = tmp_path / "unrelated"
    empty.mkdir()
    dataclasses.replace(load_clips(None).clips[-1]).save(empty / "sub0_chair_000.pt")
    assert main(["retarget", str(ckpt), "--out", str(tmp_path / "rt2"), "--compare", str(empty)]) == 1
    assert "no clip of it has a kept clip's name" in capsys.readouterr().err
    assert (tmp_path / "rt2" / REPORT_NAME).is_file()  # the retarget itself is written
