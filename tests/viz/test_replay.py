# SPDX-License-Identifier: MIT
"""Kinematic replay and ``dreamwarp replay``: .rrd files read back with Rerun's own reader."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from dreamwarp.assets.objects import get_object
from dreamwarp.assets.smplx import BODY_NAMES, body_index
from dreamwarp.cli import main
from dreamwarp.data.clip import ClipError, HoiClip, load_clip
from dreamwarp.viz import rerun_log as rl
from dreamwarp.viz.replay import ReplayConfig, replay_clips, select_clips
from dreamwarp.viz.rerun_log import DEFAULT_STYLE as S

L_WRIST = body_index("L_Wrist")


def _slice(clip: HoiClip, start: int, stop: int) -> HoiClip:
    return replace(clip, **{f.name: getattr(clip, f.name)[start:stop] for f in fields(clip)
                            if isinstance(getattr(clip, f.name), torch.Tensor)})


def _replay(tmp_path, clips, objects, cfg=ReplayConfig()):
    path = tmp_path / "replay.rrd"
    rec = rl.open_recording("dreamwarp_test", out=path)
    summary = replay_clips(rec, clips, objects, cfg)
    rl.close_recording(rec)
    return rl.read_rrd(path), summary


def _colour(ent: rl.RrdEntity, component: str, frame: int) -> tuple[int, ...]:
    return tuple(rl.unpack_rgba(ent.latest_at(component, frame))[0])


def test_replay_real_clip_entities_frames_poses_contacts(tmp_path, omomo_dir, assets_dir):
    full = load_clip(omomo_dir / "sub2_largetable_000.pt")
    first = int((full.contact[:, L_WRIST] == 1).nonzero()[0])  # a frame where the left wrist touches the table
    lo = max(first - 3, 0)
    clip = _slice(full, lo, lo + 8)
    k = first - lo
    table = get_object("largetable", assets_dir)
    data, summary = _replay(tmp_path, [clip], {"largetable": table})
    root = "/clips/sub2_largetable_000"
    assert sorted(p for p in data if p.startswith(f"{root}/humanoid/")) == sorted(f"{root}/humanoid/{n}" for n in BODY_NAMES)
    pelvis = data[f"{root}/humanoid/Pelvis"]
    frames, rows = pelvis.temporal["Transform3D:translation"]
    assert len(np.unique(frames)) == clip.num_frames == summary.total_frames == 8
    np.testing.assert_allclose(rows[5][0], clip.body_pos[5, 0].numpy(), atol=1e-6)
    np.testing.assert_allclose(pelvis.latest_at("Transform3D:quaternion", 5)[0], clip.body_quat[5, 0].numpy(), atol=1e-6)
    wrist = data[f"{root}/humanoid/L_Wrist"]
    assert _colour(wrist, "Boxes3D:colors", k) == S.contact_on
    obj = data[f"{root}/object"]
    assert np.asarray(obj.latest_at("Mesh3D:vertex_positions", 0)).shape == (len(table.mesh.vertices), 3)
    np.testing.assert_allclose(obj.latest_at("Transform3D:translation", 7)[0], clip.obj_pos[7].numpy(), atol=1e-6)
    flag = S.object_contact if clip.obj_contact[k] > 0.5 else S.object_free
    assert _colour(obj, "Mesh3D:albedo_factor", k) == flag
    _, plot = data["/plots/sub2_largetable_000/contacts"].temporal["Scalars:scalars"]
    assert plot[k][0] == float((clip.contact[k] == 1).sum()) and plot[k][1] == float(clip.obj_contact[k])


def test_sequence_layout_puts_clips_one_after_another(tmp_path, clip_factory):
    a, b = clip_factory("sub1_box_000", t=5), clip_factory("sub1_box_001", t=7, seed=1)
    data, summary = _replay(tmp_path, [a, b], {"box": get_object("box")}, ReplayConfig(fk=True))
    assert [(c.start, c.num_frames) for c in summary.clips] == [(0, 5), (5, 7)] and summary.total_frames == 12
    pb = data["/clips/sub1_box_001/humanoid/Pelvis"]
    frames, rows = pb.temporal["Transform3D:translation"]
    assert frames.tolist() == list(range(5, 12))
    np.testing.assert_allclose(rows[0][0], b.body_pos[0, 0].numpy(), atol=1e-6)
    # shapes appear at the clip's first frame and the clip is cleared when it ends
    assert data["/clips/sub1_box_001/humanoid/Head"].temporal["Ellipsoids3D:half_sizes"][0].tolist() == [5]
    assert data["/clips/sub1_box_000"].temporal["Clear:is_recursive"][0].tolist() == [5]
    assert "/clips/sub1_box_001" not in data  # the last clip is not cleared: the timeline ends on its last frame
    # FK of the fitted skeleton: the hand-made clip is exact FK, so the ghost matches the data
    fk = data["/clips/sub1_box_000/fk/R_Wrist"]
    np.testing.assert_allclose(fk.latest_at("Transform3D:translation", 3)[0], a.body_pos[3, body_index("R_Wrist")].numpy(), atol=1e-4)
    assert _colour(fk, "Boxes3D:colors", 3) == S.ghost
    _, err = data["/plots/sub1_box_000/fk_error_cm"].temporal["Scalars:scalars"]
    assert max(float(e[0]) for e in err) < 0.1


def test_grid_layout_starts_every_clip_at_zero(tmp_path, clip_factory):
    a, b = clip_factory("sub1_box_000", t=4), clip_factory("sub1_box_001", t=6, seed=1)
    data, summary = _replay(tmp_path, [a, b], {"box": None}, ReplayConfig(layout="grid", grid_spacing=3.0, plots=False))
    assert summary.total_frames == 6
    assert data["/clips/sub1_box_001/humanoid/Pelvis"].temporal["Transform3D:translation"][0].tolist() == list(range(6))
    assert np.asarray(data["/clips/sub1_box_001"].static["Transform3D:translation"])[0].tolist() == [3.0, 0.0, 0.0]
    assert "TransformAxes3D:axis_length" in data["/clips/sub1_box_000/object"].static  # no asset: axes
    with pytest.raises(ValueError, match="layout"):
        ReplayConfig(layout="stack")
    rec = rl.open_recording("dreamwarp_test", out=tmp_path / "x.rrd")
    with pytest.raises(ClipError, match="different frame rates"):
        replay_clips(rec, [a, replace(b, fps=60.0)], {"box": None}, ReplayConfig(layout="sequence"))
    rl.close_recording(rec)


def test_select_clips(clip_factory):
    clips = [clip_factory(f"sub1_box_00{i}", t=3) for i in range(3)]
    assert [c.name for c in select_clips(clips, ["sub1_box_002", "sub1_box_000"])] == ["sub1_box_002", "sub1_box_000"]
    assert len(select_clips(clips, max_clips=2)) == 2
    with pytest.raises(ClipError, match="no clip named sub1_box_009"):
        select_clips(clips, ["sub1_box_009"])


def test_cli_replay_writes_rrd_and_reports_errors(tmp_path, clip_factory, monkeypatch, capsys):
    clip = clip_factory("sub3_box_000", t=5)
    clip.save(tmp_path / "sub3_box_000.pt")
    out = tmp_path / "r.rrd"
    assert main(["replay", str(tmp_path), "--out", str(out), "--fk"]) == 0
    assert "1 clip(s), 5 frames" in capsys.readouterr().out
    data = rl.read_rrd(out)
    assert sum(p.startswith("/clips/sub3_box_000/humanoid/") for p in data) == 52
    assert sum(p.startswith("/clips/sub3_box_000/fk/") for p in data) == 52
    assert main(["replay", str(tmp_path), "--clip", "nope", "--out", str(out)]) == 2
    assert "no clip named nope" in capsys.readouterr().err
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(rl.sys, "platform", "linux")
    assert main(["replay", str(tmp_path), "--spawn"]) == 2  # no viewer is started: the check fails first
    err = capsys.readouterr().err
    assert "no display" in err or "no `rerun`" in err


def test_cli_replay_default_clips(tmp_path):
    out = tmp_path / "d.rrd"
    assert main(["replay", "--max-clips", "1", "--out", str(out)]) == 0
    data = rl.read_rrd(out)
    assert sum("/humanoid/" in p for p in data) == 52 and any(p.endswith("/object") for p in data)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_cli_connect_streams_to_a_running_rerun_process(tmp_path, clip_factory):
    """--connect, end to end: the `rerun` CLI (headless, no viewer window) receives and saves the stream."""
    import rerun_cli

    bundled = Path(rerun_cli.__file__).parent / "rerun"  # the binary itself, not the Python wrapper on PATH
    exe = str(bundled) if bundled.is_file() else shutil.which("rerun")
    assert exe is not None, "the `rerun` executable (part of the pinned rerun-sdk) is missing"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    clip_factory("sub3_box_000", t=4).save(tmp_path / "sub3_box_000.pt")
    received = tmp_path / "received.rrd"
    proc = subprocess.Popen([exe, "--port", str(port), "--save", str(received)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        deadline = time.monotonic() + 20
        while True:
            try:
                rl.check_viewer_reachable(url, timeout=0.5)
                break
            except rl.ViewerUnavailable:
                if time.monotonic() > deadline or proc.poll() is not None:
                    pytest.fail("the rerun receiver did not start")
                time.sleep(0.2)
        assert main(["replay", str(tmp_path / "sub3_box_000.pt"), "--connect", url]) == 0
    finally:
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the receiver finishes its file
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    data = rl.read_rrd(received)
    assert sum(p.startswith("/clips/sub3_box_000/humanoid/") for p in data) == 52
    assert data["/clips/sub3_box_000/humanoid/Pelvis"].temporal["Transform3D:translation"][0].tolist() == [0, 1, 2, 3]
