# SPDX-License-Identifier: MIT
"""``dreamwarp replay --robot g1``: clips retargeted to the G1 by (cached) IK, read back from the .rrd.

15 frames of a real OMOMO table clip and 30 IK iterations keep it short; skips without ../shared.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamwarp.assets import motion_ik_cache
from dreamwarp.assets.g1 import link_transforms, parse_urdf
from dreamwarp.assets.motion_ik import MotionIKConfig
from dreamwarp.assets.robots import get_robot
from dreamwarp.cli import main
from dreamwarp.data.dataset import load_clips
from dreamwarp.viz.robot_replay import RobotReplayConfig
from dreamwarp.viz.rrd_read import read_rrd, unpack_rgba

FRAMES = 15
FAST_IK = dataclasses.replace(MotionIKConfig(), iterations=30, lr=0.05)
ROOT = "/clips/sub2_largetable_000"


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory, omomo_dir):
    """A folder holding the first FRAMES frames of sub2_largetable_000 in the clip format."""
    d = tmp_path_factory.mktemp("clips")
    raw = torch.load(omomo_dir / "sub2_largetable_000.pt", map_location="cpu", weights_only=True)
    torch.save(raw[:FRAMES].clone(), d / "sub2_largetable_000.pt")
    return d


@pytest.fixture(scope="module")
def g1_replay(fast_ik, clip_dir, assets_dir, tmp_path_factory):
    """``replay DIR --robot g1 --show-source --out F.rrd``: (the .rrd read back, the spec, the clip, its motion).
    The replay gets a motion cache of its own (the module's fast_ik folder is shared with the tests that ran
    before, whichever they were), so the one file it holds is the replay's."""
    out = tmp_path_factory.mktemp("rrd") / "g1.rrd"
    cache = tmp_path_factory.mktemp("g1_replay_ik")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(motion_ik_cache, "default_cache_dir", lambda: cache)
        rc = main(["replay", str(clip_dir), "--robot", "g1", "--show-source", "--assets", str(assets_dir), "--out",
                   str(out)])
        assert rc == 0 and out.is_file()
        assert len(list(cache.glob("*.npz"))) == 1
        spec = get_robot("g1", assets_dir)
        clip = load_clips(clip_dir).clips[0]
        motion = motion_ik_cache.retargeted_motions(spec, [clip])[0]  # the cached solve the replay wrote
        assert len(list(cache.glob("*.npz"))) == 1  # read, not solved again
    return read_rrd(out), spec, clip, motion


def test_robot_bodies_at_the_fk_of_the_retargeted_motion(g1_replay):
    data, spec, _, m = g1_replay
    bodies = sorted(p for p in data if p.startswith(f"{ROOT}/robot/"))
    assert bodies == sorted(f"{ROOT}/robot/{b.name}" for b in spec.bodies)
    links, joints = parse_urdf(spec.urdf)  # independent FK: scipy rotations, 4x4 products
    for f in (0, 7, FRAMES - 1):
        root = np.eye(4)
        root[:3, :3] = Rotation.from_quat(m.root_quat[f].double().numpy()).as_matrix()  # xyzw
        root[:3, 3] = m.root_pos[f].double().numpy()
        q = {n: float(m.joint_q[f, d]) for d, n in enumerate(spec.dof_joint_names)}
        want = link_transforms(links, joints, q, root)
        for name in ("pelvis", "left_ankle_roll_link", "right_wrist_yaw_link", "torso_link"):
            ent = data[f"{ROOT}/robot/{name}"]
            np.testing.assert_allclose(ent.latest_at("Transform3D:translation", f)[0], want[name][:3, 3], atol=1e-4)
            got = Rotation.from_quat(ent.latest_at("Transform3D:quaternion", f)[0]).as_matrix()
            np.testing.assert_allclose(got, want[name][:3, :3], atol=1e-4)
    # bodies drawn as their Newton shapes (meshes), the wrist moves over the clip
    assert "Mesh3D:vertex_positions" in data[f"{ROOT}/robot/right_wrist_yaw_link"].static or \
        "Mesh3D:vertex_positions" in data[f"{ROOT}/robot/right_wrist_yaw_link"].temporal


def test_targets_key_bodies_and_source_points_per_frame(g1_replay):
    data, spec, clip, m = g1_replay
    k = len(spec.key_body_ids)
    cfg = RobotReplayConfig()
    for name, want, colour in (("ik_targets", m.targets, cfg.target_color), ("ik_key_bodies", m.key_pos, cfg.key_color)):
        ent = data[f"{ROOT}/{name}"]
        frames, rows = ent.temporal["Points3D:positions"]
        assert list(frames) == list(range(FRAMES))
        assert all(np.asarray(r).shape == (k, 3) for r in rows)
        np.testing.assert_allclose(rows[9], want[9].numpy(), atol=1e-5)
        assert tuple(unpack_rgba(ent.latest_at("Points3D:colors", 0))[0]) == colour
    # the two differ (targets vs solution) by about the fit, not by nothing
    assert 0.0 < float((m.key_pos - m.targets).norm(dim=-1).mean()) < 0.2
    src = data[f"{ROOT}/source_key_bodies"].temporal["Points3D:positions"][1]
    ids = [spec.clip_body_ids[b] for b in spec.key_body_ids]
    s = spec.reference_xy_scale
    np.testing.assert_allclose(src[4], clip.body_pos[4, ids].numpy() * np.array([s, s, 1.0]), atol=1e-5)


def test_object_placed_as_the_keypoint_reference(g1_replay):
    data, spec, clip, _ = g1_replay
    obj = data[f"{ROOT}/object"]
    s = spec.reference_xy_scale
    assert s != 1.0  # the G1's scaling is what this checks
    want = clip.obj_pos[5].numpy() * np.array([s, s, 1.0])
    np.testing.assert_allclose(obj.latest_at("Transform3D:translation", 5)[0], want, atol=1e-5)
    np.testing.assert_allclose(obj.latest_at("Transform3D:quaternion", 5)[0], clip.obj_quat[5].numpy(), atol=1e-6)
    assert "Mesh3D:vertex_positions" in obj.static or "Mesh3D:vertex_positions" in obj.temporal
    err = data["/plots/sub2_largetable_000/ik_error_cm"].temporal["Scalars:scalars"]
    assert len(err[0]) == FRAMES


@pytest.mark.parametrize(("flags", "needle"), [(["--robot", "g1", "--fk"], "--fk"),
                                               (["--show-source"], "--show-source")])
def test_meaningless_flag_combinations_are_refused(flags, needle, clip_dir, tmp_path, capsys):
    out = tmp_path / "x.rrd"
    assert main(["replay", str(clip_dir), *flags, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and needle in err
    assert not out.exists()


@pytest.mark.parametrize("layout", ["sequence", "grid"])
def test_two_clips_in_sequence_and_grid(g1_replay, layout, tmp_path):
    from dreamwarp.viz import rerun_log as rl
    from dreamwarp.viz.robot_replay import replay_robot_clips

    _, spec, clip, m = g1_replay
    other = dataclasses.replace(clip, name="sub2_largetable_copy")
    path = tmp_path / "two.rrd"
    rec = rl.open_recording("dreamwarp_test", out=path)
    summary = replay_robot_clips(rec, spec, [clip, other], [m, m], {"largetable": None}, RobotReplayConfig(layout=layout))
    rl.close_recording(rec)
    data = read_rrd(path)
    first = data[f"{ROOT}/robot/pelvis"].temporal["Transform3D:translation"]
    second = data["/clips/sub2_largetable_copy/robot/pelvis"].temporal["Transform3D:translation"]
    start = FRAMES if layout == "sequence" else 0
    assert [s.start for s in summary.clips] == [0, start]
    assert list(second[0]) == list(range(start, start + FRAMES))
    np.testing.assert_allclose(second[1][3], first[1][3], atol=1e-6)  # the same motion, shifted on the timeline
    if layout == "grid":
        offset = data["/clips/sub2_largetable_copy"].static["Transform3D:translation"]
        np.testing.assert_allclose(offset[0], [RobotReplayConfig().grid_spacing, 0.0, 0.0])
    else:  # the first clip is cleared where the second starts, the last one stays
        clears = {k: v[0] for k, v in data[ROOT].temporal.items() if k.startswith("Clear")}
        assert clears and all(list(f) == [FRAMES] for f in clears.values())
        assert not any(k.startswith("Clear") for k in data.get("/clips/sub2_largetable_copy", rl.RrdEntity()).temporal)
    with pytest.raises(ValueError, match="2 clips"):
        replay_robot_clips(rec, spec, [clip, other], [m], {"largetable": None})


def test_g1_nohands_ik_name_replays_the_hand_less_g1(fast_ik, clip_dir, assets_dir, tmp_path):
    out = tmp_path / "nohands.rrd"
    assert main(["replay", str(clip_dir), "--robot", "g1-nohands-ik", "--max-clips", "1", "--assets", str(assets_dir),
                 "--out", str(out)]) == 0
    spec = get_robot("g1-nohands", assets_dir)
    data = read_rrd(out)
    assert sorted(p for p in data if p.startswith(f"{ROOT}/robot/")) == sorted(f"{ROOT}/robot/{b.name}" for b in spec.bodies)
    assert not any("hand_thumb" in b.name for b in spec.bodies)
    m = motion_ik_cache.retargeted_motions(spec, load_clips(clip_dir).clips)[0]
    np.testing.assert_allclose(data[f"{ROOT}/robot/{spec.bodies[0].name}"].latest_at("Transform3D:translation", 4)[0],
                               m.root_pos[4].numpy(), atol=1e-5)
    assert len(data[f"{ROOT}/ik_targets"].latest_at("Points3D:positions", 4)) == len(spec.key_body_ids)
