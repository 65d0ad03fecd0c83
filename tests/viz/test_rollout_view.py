# SPDX-License-Identifier: MIT
"""Policy rollouts in Rerun (dreamwarp view): recordings read back with Rerun's own reader and compared with
what the simulator and the env gave, captured independently in the test."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from dreamwarp.assets.smplx import BODY_NAMES, body_index
from dreamwarp.cli import main
from dreamwarp.env.hoi_env import HoiEnv
from dreamwarp.learn.runners.teacher import load_teacher, select_clips
from dreamwarp.rotations import quat_apply
from dreamwarp.tasks.terminations import TerminationConfig
from dreamwarp.viz import rerun_log as rl
from dreamwarp.viz.rerun_log import DEFAULT_STYLE as S
from dreamwarp.viz.rollout_record import ExtraStream, RolloutRecord, record_rollout
from dreamwarp.viz.rollout_view import (
    episode_events,
    ghost_contact_colors,
    log_rollout,
    rollout_blueprint,
    sim_contact_labels,
)
from dreamwarp.viz.teacher_rollout import teacher_actor

L_WRIST = body_index("L_Wrist")
STEPS, ROLLOUT_LENGTH = 10, 4  # episodes time out every 3 steps: several ends in a short rollout


def _blueprint_views(path) -> list[dict]:
    """The views of an .rrd's blueprint store: kind, name, origin and contents queries."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    (store,) = reader.blueprints()
    views: dict[str, dict] = {}
    for chunk in reader.stream(store=store).to_chunks():
        rb = chunk.to_record_batch()
        if not chunk.entity_path.startswith("/view/"):
            continue
        key = chunk.entity_path.split("/")[2]
        v = views.setdefault(key, {})
        for col, name in (("ViewBlueprint:class_identifier", "kind"), ("ViewBlueprint:display_name", "name"),
                          ("ViewBlueprint:space_origin", "origin"), ("ViewContents:query", "contents")):
            if col in rb.schema.names:
                values = rb.column(col)[rb.num_rows - 1].values.to_pylist()
                v[name] = values if name == "contents" else values[0]
    return list(views.values())


@pytest.fixture(scope="module")
def teacher(tiny_teacher_run):
    return load_teacher(tiny_teacher_run / "model_000001.pt")


@pytest.fixture(scope="module")
def captured(teacher, tmp_path_factory):
    """A 2-env auto-reset rollout with the camera, recorded and logged, plus what the test saw itself: the
    simulator state and observation handed to the policy at every frame, and every step's info."""
    policy, cfg = teacher
    env_cfg = dataclasses.replace(cfg.env_config(num_envs=2, terminations=TerminationConfig(rollout_length=ROLLOUT_LENGTH)),
                                  camera=True)
    env = HoiEnv(env_cfg, select_clips(cfg), assets_dir=cfg.assets)
    seen, infos = [], []
    actor = teacher_actor(policy)

    def act(obs):
        s = env.sim.state
        ref = env.motion.reference(env.clip, env.progress, (0,))
        seen.append({"body_pos": s.body_pos.clone(), "obj_pos": s.obj_pos.clone(), "obj_quat": s.obj_quat.clone(),
                     "image": obs["image"].clone(), "ref_body_pos": ref.body_pos[:, 0].clone(), "ref_contact": ref.contact[:, 0].clone()})
        return actor(obs)

    step = env.step

    def spy_step(actions, **kw):
        out = step(actions, **kw)
        _, reward, term, trunc, info = out
        infos.append({"reward": reward.clone(), "done": (term | trunc).clone(), "terms": {k: v.clone() for k, v in info["reward_terms"].items()},
                      "kb": info["key_body_error"].clone(), "obj": info["object_error"].clone(),
                      "reasons": {k: v.clone() for k, v in info["termination_reasons"].items()}})
        return out

    env.step = spy_step
    offset = torch.tensor([0.0, 0.0, 0.25])
    extras = {"predicted_object": ExtraStream("object_pose"), "depth_recon": ExtraStream("depth", meter=0.5)}

    def extras_fn(frame, obs, info):
        s = env.sim.state
        return {"predicted_object": torch.cat([s.obj_pos + offset, s.obj_quat], -1), "depth_recon": 1.0 - obs["image"][:, 0]}

    record = record_rollout(env, act, STEPS, mode="auto_reset", extras=extras, extras_fn=extras_fn)
    path = tmp_path_factory.mktemp("view") / "rollout.rrd"
    rec = rl.open_recording("dreamwarp_test", out=path)
    rec.send_blueprint(rollout_blueprint(2, camera=True, extras=extras, fps=record.fps))
    summary = log_rollout(rec, record, object_mesh=env.asset.mesh, extras=extras)
    rl.close_recording(rec)
    return {"record": record, "seen": seen, "infos": infos, "data": rl.read_rrd(path), "path": path, "summary": summary,
            "env": env, "offset": offset}


def test_entities_timelines_and_poses_equal_the_simulator(captured):
    data, seen, record = captured["data"], captured["seen"], captured["record"]
    assert record.frames == STEPS + 1 and len(seen) == STEPS  # the policy acts at frames 0 .. STEPS - 1
    for i in range(2):
        w = f"/world/env_{i}"
        assert sorted(p for p in data if p.startswith(f"{w}/humanoid/")) == sorted(f"{w}/humanoid/{n}" for n in BODY_NAMES)
        assert sum(p.startswith(f"{w}/reference/") for p in data) == 52
        for p in (f"{w}/object", f"{w}/reference_object", f"{w}/ig", f"/camera/env_{i}/depth", f"/camera/env_{i}/object_mask",
                  f"/camera/env_{i}/segmentation", f"/plots/env_{i}/reward", f"/plots/env_{i}/reward_terms",
                  f"/plots/env_{i}/errors", f"/events/env_{i}"):
            assert p in data, p
    assert np.asarray(data["/world/env_1"].static["Transform3D:translation"])[0].tolist() == [3.0, 0.0, 0.0]
    pelvis = data["/world/env_1/humanoid/Pelvis"]
    frames, _ = pelvis.temporal["Transform3D:translation"]
    assert frames.tolist() == list(range(STEPS + 1))
    for k in (0, 3, STEPS - 1):  # the auto-reset frames included (3, 6, 9 end an episode)
        for i in range(2):
            h = data[f"/world/env_{i}/humanoid/L_Wrist"]
            np.testing.assert_allclose(h.latest_at("Transform3D:translation", k)[0], seen[k]["body_pos"][i, L_WRIST].numpy(), atol=1e-6)
            o = data[f"/world/env_{i}/object"]
            np.testing.assert_allclose(o.latest_at("Transform3D:translation", k)[0], seen[k]["obj_pos"][i].numpy(), atol=1e-6)
            g = data[f"/world/env_{i}/reference/Head"]
            np.testing.assert_allclose(g.latest_at("Transform3D:translation", k)[0],
                                       seen[k]["ref_body_pos"][i, body_index("Head")].numpy(), atol=1e-6)
            # the ghost's colour is its reference label's, translucent
            label = int(seen[k]["ref_contact"][i, L_WRIST])
            expect = {1: S.contact_on[:3], 0: S.ghost[:3], -1: S.contact_off[:3]}[label] + (S.ghost[3],)
            ghost_wrist = data[f"/world/env_{i}/reference/L_Wrist"]
            assert tuple(rl.unpack_rgba(ghost_wrist.latest_at("Boxes3D:colors", k))[0]) == expect
    # the time timeline is frame / control rate
    t_frames, _ = rl.read_rrd(captured["path"], index="time")["/world/env_0/humanoid/Pelvis"].temporal["Transform3D:translation"]
    np.testing.assert_allclose(t_frames.astype(np.int64) / 1e9, np.arange(STEPS + 1) / 30.0, atol=1e-6)


def test_interaction_graph_lines_end_on_the_nearest_object_point(captured):
    data, seen, env = captured["data"], captured["seen"], captured["env"]
    points = env.object_points.cpu()  # [P, 3] object frame
    k = 5
    _, strips = data["/world/env_0/ig"].temporal["LineStrips3D:strips"]
    lines = np.stack(strips[k])  # [52, 2, 3]
    assert lines.shape == (52, 2, 3)
    s = seen[k]
    world = s["obj_pos"][0] + quat_apply(s["obj_quat"][0].expand(len(points), 4), points)  # [P, 3]
    nearest = world[torch.cdist(s["body_pos"][0], world).argmin(dim=1)]  # brute force over every point
    np.testing.assert_allclose(lines[:, 0], s["body_pos"][0].numpy(), atol=1e-6)
    np.testing.assert_allclose(lines[:, 1], nearest.numpy(), atol=1e-5)


def test_reward_terms_errors_images_and_extras_equal_what_the_env_gave(captured):
    data, infos, seen = captured["data"], captured["infos"], captured["seen"]
    names = list(infos[0]["terms"])
    for i in range(2):
        terms = data[f"/plots/env_{i}/reward_terms"]
        assert terms.static["SeriesLines:names"] == [f"{n} (env {i})" for n in names]
        frames, rows = terms.temporal["Scalars:scalars"]
        assert frames.tolist() == list(range(1, STEPS + 1))
        expect = np.stack([torch.stack([info["terms"][n][i] for n in names]).numpy() for info in infos])
        np.testing.assert_allclose(np.stack(rows), expect, rtol=1e-6, atol=1e-7)
        _, err = data[f"/plots/env_{i}/errors"].temporal["Scalars:scalars"]
        np.testing.assert_allclose(np.stack(err), np.stack([[info["kb"][i], info["obj"][i]] for info in infos]), rtol=1e-6)
        _, reward = data[f"/plots/env_{i}/reward"].temporal["Scalars:scalars"]
        np.testing.assert_allclose(np.concatenate(reward), [float(info["reward"][i]) for info in infos], rtol=1e-6)
    _, depth = data["/camera/env_1/depth"].temporal["DepthImage:buffer"]
    np.testing.assert_array_equal(np.asarray(depth[4][0], np.uint8).view(np.float32).reshape(32, 32), seen[4]["image"][1, 0].numpy())
    _, mask = data["/camera/env_1/object_mask"].temporal["Image:buffer"]
    np.testing.assert_array_equal(np.asarray(mask[4][0], np.uint8).view(np.float32).reshape(32, 32), seen[4]["image"][1, 1].numpy())
    assert data["/camera/env_0/depth"].static["DepthImage:meter"][0] == pytest.approx(0.5)  # depth = min(z, 2 m) / 2
    # extra streams: a pose beside the true object, an image beside the camera's
    pred = data["/world/env_0/predicted_object"]
    np.testing.assert_allclose(pred.latest_at("Transform3D:translation", 2)[0], (seen[2]["obj_pos"][0] + captured["offset"]).numpy(), atol=1e-6)
    _, recon = data["/camera/env_0/depth_recon"].temporal["DepthImage:buffer"]
    np.testing.assert_allclose(np.asarray(recon[3][0], np.uint8).view(np.float32).reshape(32, 32), 1.0 - seen[3]["image"][0, 0].numpy())


def test_episode_ends_are_logged_once_each_with_their_reason(captured):
    data, infos = captured["data"], captured["infos"]
    dones = torch.stack([info["done"] for info in infos])  # [T, N]
    assert int(dones.sum()) >= 4  # every env timed out at least twice
    ended = 0
    for i in range(2):
        frames, texts = data[f"/events/env_{i}"].temporal["TextLog:text"]
        ends = [(int(f), t[0]) for f, t in zip(frames, texts) if "ended" in t[0]]
        ended += len(ends)
        assert [f for f, _ in ends] == (torch.nonzero(dones[:, i]).flatten() + 1).tolist()
        for f, text in ends:  # every reason that held, as info["termination_reasons"] gave them
            held = [k for k, v in infos[f - 1]["reasons"].items() if v[i]]
            assert held and all(k in text for k in held), (held, text)
        assert sum("starts" in t[0] for t in texts) == len(ends) + 1  # auto-reset: a new episode at each end
        marks, _ = data[f"/plots/env_{i}/episode_end"].temporal["Scalars:scalars"]
        assert marks.tolist() == [f for f, _ in ends]
    assert ended == int(dones.sum()) == captured["summary"].episode_ends


def test_blueprint_lays_out_world_cameras_plots_and_events(captured):
    views = _blueprint_views(captured["path"])
    by_name = {v["name"]: v for v in views}
    assert by_name["rollout"]["kind"] == "3D" and by_name["rollout"]["contents"] == ["/world/**"]
    for c in ("depth", "object_mask", "segmentation", "depth_recon"):
        assert by_name[f"{c} (env 1)"]["kind"] == "2D" and by_name[f"{c} (env 1)"]["origin"] == f"/camera/env_1/{c}"
    assert by_name["reward terms"]["kind"] == "TimeSeries"
    assert set(by_name["reward terms"]["contents"]) == {"/plots/env_0/reward_terms", "/plots/env_1/reward_terms"}
    assert "/plots/env_0/episode_end" in by_name["tracking errors"]["contents"]
    assert by_name["episodes"]["kind"] == "TextLog" and by_name["episodes"]["origin"] == "/events"



def test_a_policy_adapter_is_reset_and_told_of_episode_starts(captured, teacher):
    """record_rollout takes an adapter (act, reset, episode_start; dreamwarp.eval.policy_adapter's protocol)."""
    env = captured["env"]
    del env.step  # the fixture's spy: later steps are this test's own
    actor = teacher_actor(teacher[0])

    class Adapter:
        def __init__(self):
            self.resets, self.starts = [], []

        def reset(self, num_envs, num_actions, device):
            self.resets.append((num_envs, num_actions, str(device)))

        def act(self, obs):
            return actor(obs)

        def episode_start(self, mask):
            self.starts.append(mask.clone())

    adapter = Adapter()
    record = record_rollout(env, adapter, ROLLOUT_LENGTH, mode="auto_reset")
    assert adapter.resets == [(2, env.num_actions, "cpu")]
    np.testing.assert_array_equal(torch.stack(adapter.starts).numpy(), record.done[1:])
    assert record.done[ROLLOUT_LENGTH - 1].all()  # every env timed out after ROLLOUT_LENGTH - 1 steps

def _record(done_rows: dict[int, list[int]], mode: str, frames: int = 6, n: int = 2) -> RolloutRecord:
    """A hand-made record: envs end at the given frames (timeouts), everything else zero."""
    z = lambda *s, dt=np.float32: np.zeros((frames, n) + s, dt)
    state = {k: z(52, 3) for k in ("body_pos", "ref_body_pos", "ig_point")}
    state |= {k: z(52, 4) for k in ("body_quat", "ref_body_quat")} | {k: z(52) for k in ("body_contact", "ref_contact")}
    state |= {"obj_pos": z(3), "ref_obj_pos": z(3), "obj_quat": z(4), "ref_obj_quat": z(4), "obj_contact": z(), "ref_obj_contact": z(),
              "clip": z(dt=np.int64), "clip_frame": z(dt=np.int64)}
    step = {"reward": z(), "key_body_error": z(), "object_error": z(), "episode_return": z(), "episode_length": z(dt=np.int64),
            "terminated": z(dt=bool), "truncated": z(dt=bool), "reward_terms": z(1), "reasons": z(2, dt=bool)}
    for i, rows in done_rows.items():
        for f in rows:
            step["truncated"][f, i] = True
            step["reasons"][f, i, 1] = True
    step["terminated"][0, 0] = True  # row 0 is no step: never an end
    last = np.full(n, frames - 1)
    if mode == "eval":
        last = np.array([min(done_rows.get(i, [frames - 1])) for i in range(n)])
    return RolloutRecord(mode, 30.0, ["clip_a"], "box", state, step, ["r"], ["fall", "rollout_end"], last)


def test_episode_events_count_ends_and_starts():
    auto = _record({0: [2, 4], 1: [3]}, "auto_reset")
    events = episode_events(auto)
    assert sum("ended" in e[3] for e in events) == 3 == int(auto.done.sum())
    assert sum("starts" in e[3] for e in events) == 2 + 3
    assert [e[0] for e in events] == sorted(e[0] for e in events)
    ev = _record({0: [2, 4], 1: [3]}, "eval")  # eval mode: an env's rows end at its first end
    assert ev.last_frame.tolist() == [2, 3] and int(ev.done.sum()) == 2
    assert [e[2] for e in episode_events(ev) if "ended" in e[3]] == ["INFO", "INFO"]  # timeouts are not failures


def test_contact_colours():
    c = ghost_contact_colors(np.array([[1.0, 0.0, -1.0]]))
    assert [tuple(x) for x in c[0]] == [S.contact_on[:3] + (S.ghost[3],), S.ghost, S.contact_off[:3] + (S.ghost[3],)]
    with pytest.raises(ValueError, match="-1, 0 or 1"):
        ghost_contact_colors(np.array([2.0]))
    # touching the object: 1, touching it where the reference forbids it: -1, not touching: 0
    assert sim_contact_labels(np.array([1.0, 1.0, 0.0, 0.0]), np.array([1.0, -1.0, -1.0, 1.0])).tolist() == [1.0, -1.0, 0.0, 0.0]


def test_cli_view_eval_mode_writes_rows_up_to_each_end(tiny_teacher_run, tmp_path, capsys):
    out = tmp_path / "v.rrd"
    names = [c.name for c in select_clips(load_teacher(tiny_teacher_run / "model_000001.pt")[1])][:2]
    args = ["view", str(tiny_teacher_run), "--clip", names[0], "--clip", names[1], "--steps", "6", "--no-ig", "--out", str(out)]
    assert main(args) == 0
    msg = capsys.readouterr().out
    assert "2 env(s), 6 steps" in msg and "logging" in msg and str(out) in msg
    data = rl.read_rrd(out)
    assert "/world/env_0/ig" not in data and "/camera/env_1/depth" in data
    for i, name in enumerate(names):
        frames, texts = data[f"/events/env_{i}"].temporal["TextLog:text"]
        assert texts[0][0] == f"env {i}: episode 1 starts on {name} frame 0"
        pelvis, _ = data[f"/world/env_{i}/humanoid/Pelvis"].temporal["Transform3D:translation"]
        ends = [int(f) for f, t in zip(frames, texts) if "ended" in t[0]]
        assert pelvis.tolist() == list(range((ends[0] if ends else 6) + 1))  # an env's rows stop at its end
    assert not list(tmp_path.glob(".*partial*"))


def test_cli_view_of_a_broken_student_checkpoint_is_one_error_line(tmp_path, capsys):
    run = tmp_path / "student"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"teachers": ["t/model_000001.pt"], "algorithm": {}, "world_model": "wm",
                                                 "ppo": {}}))
    (run / "model_000001.pt").write_bytes(b"")
    assert main(["view", str(run), "--out", str(tmp_path / "s.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s.rrd").exists()


def test_cli_view_out_a_folder_is_one_error_line(tiny_teacher_run, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "dreamwarp.cli", "view", str(tiny_teacher_run), "--out", str(tmp_path)],
                          check=False, capture_output=True, text=True, timeout=600, env={**os.environ, "CI": "1"})
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith("Warp CUDA warning")]
    assert len(lines) == 1 and lines[0].startswith("error:") and str(tmp_path) in lines[0] and "is a folder" in lines[0], proc.stderr
    assert proc.stdout == ""
