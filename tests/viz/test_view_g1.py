# SPDX-License-Identifier: MIT
"""``dreamwarp view`` of G1 checkpoints: the recording, read back with Rerun's own reader, has one
humanoid entity per G1 link drawn as the simulator's Newton model has it, the logged poses are Newton's body
transforms at each step, the contact colours cover every link, and the reference ghost is the 20 key links at
the clip's SMPL-X bodies InterMimic's ``keyIndex`` (docs/sources.md#g1) maps them to (xy x 0.75).

The checkpoints are untrained (a freshly initialised teacher saved as train-teacher writes ``model_000000``; an
untrained student and world model of a G1 teacher's sizes): viewing needs no training, only the G1 env (~50-90 s
per build on the 2-core CPU). The expected values come from Newton's arrays (``state_0.body_q``, the model's
shape arrays, transformed here with numpy) and from the clip file, not from the package's logging code. The
hand-less G1's drawn links are checked against its MJCF geoms (no env). Skips without ../shared (the G1's asset
is not in git)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.data.dataset import load_clips
from dreamwarp.learn.runners.checkpoint import (
    checkpoint_path,
    save_checkpoint,
    save_config,
)
from dreamwarp.learn.runners.teacher import TeacherRunConfig, make_policy
from dreamwarp.viz import rerun_log as rl
from dreamwarp.viz import teacher_rollout as tr
from dreamwarp.viz.rerun_log import DEFAULT_STYLE as S

pytestmark = pytest.mark.usefixtures("one_torch_thread")
STEPS = 5
KEY_INDEX = (1, 2, 3, 5, 6, 7, 9, 13, 15, 16, 17, 20, 23, 32, 34, 35, 36, 39, 42, 51)  # InterMimic keyIndex (docs/sources.md#g1)
KEY_LINKS = ("left_hip_yaw_link", "left_knee_link", "left_ankle_roll_link", "right_hip_yaw_link", "right_knee_link",
             "right_ankle_roll_link", "torso_link", "mid360_link", "left_shoulder_yaw_link", "left_elbow_link",
             "left_wrist_yaw_link", "left_hand_index_tip_link", "left_hand_middle_tip_link", "left_hand_thumb_tip_link",
             "right_shoulder_yaw_link", "right_elbow_link", "right_wrist_yaw_link", "right_hand_index_tip_link",
             "right_hand_middle_tip_link", "right_hand_thumb_tip_link")  # InterMimic keyBodies, in keyIndex order
CONVEX_MESH = 10  # newton.GeoType.CONVEX_MESH


@pytest.fixture(scope="module")
def g1(assets_dir):
    from dreamwarp.assets.robots import get_robot

    return get_robot("g1", assets_dir)


def _rot(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _spy_env(env, seen: list) -> None:
    """Keep Newton's body transforms [B, 7] of world 0 and the per-body object contacts after every step."""
    step, nb = env.step, env.robot.num_bodies

    def spy(*args, **kwargs):
        out = step(*args, **kwargs)
        seen.append({"body_q": env.sim.state_0.body_q.numpy()[:nb].copy(),
                     "contact": env.contacts.body_contact_object[0].numpy().copy(),
                     "progress": int(env.progress[0])})
        return out

    env.step = spy


@pytest.fixture(scope="module")
def teacher_view(g1, assets_dir, tmp_path_factory):
    """``dreamwarp view`` of an untrained G1 teacher for 5 steps; the env and what the simulator held at each step."""
    folder = tmp_path_factory.mktemp("g1_teacher")
    cfg = TeacherRunConfig.from_preset("tiny", object_name="box", robot="g1", assets=str(assets_dir))
    save_config(folder, cfg)
    torch.manual_seed(0)
    save_checkpoint(checkpoint_path(folder, 0), {"iteration": 0, "algorithm": {"policy": make_policy(cfg).state_dict()},
                                                 "config": None})
    seen, views = [], []
    record_rollout = tr.record_rollout

    def spy_record(env, *args, **kwargs):
        _spy_env(env, seen)
        return record_rollout(env, *args, **kwargs)

    view_teacher = tr.view_teacher

    def spy_view(*args, **kwargs):
        views.append(view_teacher(*args, **kwargs))
        return views[-1]

    out = folder / "view.rrd"
    mp = pytest.MonkeyPatch()
    mp.setattr(tr, "record_rollout", spy_record)
    mp.setattr(tr, "view_teacher", spy_view)
    try:
        assert main(["view", str(checkpoint_path(folder, 0)), "--steps", str(STEPS), "--out", str(out)]) == 0
    finally:
        mp.undo()
    (view,) = views
    return {"view": view, "seen": seen, "data": rl.read_rrd(out)}


def _check_humanoid(data: dict, view, seen: list, g1) -> None:
    """59 link entities with Newton's shapes, poses equal to Newton's body transforms, contact colours on every link."""
    env, record = view.env, view.record
    assert env.robot.name == g1.name and record.robot is env.robot and record.frames == STEPS + 1
    w = "/world/env_0"
    hum = sorted(p for p in data if p.startswith(f"{w}/humanoid/"))
    assert hum == sorted(f"{w}/humanoid/{n}" for n in g1.body_names) and len(hum) == g1.num_bodies == 59
    # shapes: each link's mesh is its Newton convex hulls in the link frame (shape_transform applied here)
    m = env.sim.model
    body, kind, xf = m.shape_body.numpy(), m.shape_type.numpy(), m.shape_transform.numpy()
    scale = m.shape_scale.numpy()
    checked = 0
    for b, name in enumerate(g1.body_names):
        ent = data[f"{w}/humanoid/{name}"]
        mine = np.flatnonzero(body == b)  # world 0's bodies come first in the model
        if len(mine) == 0:  # no Newton shape (pelvis, mounts, finger tips): the spec's 2 cm sphere
            assert np.allclose(ent.static["Ellipsoids3D:half_sizes"][0], 0.02)
            continue
        verts = np.asarray(ent.static["Mesh3D:vertex_positions"])
        if all(kind[s] == CONVEX_MESH for s in mine):
            want = np.concatenate([np.asarray(m.shape_source[s].vertices) * scale[s] @ _rot(xf[s, 3:]).T + xf[s, :3]
                                   for s in mine])
            np.testing.assert_allclose(verts, want, atol=1e-6)
            checked += 1
        else:  # boxes / cylinders: tessellated, inside their shape's bounding sphere
            assert len(verts) > 0
    assert checked >= 40  # the G1's 40 collision meshes
    # poses: Newton's body_q of world 0 after each step, every link
    assert len(seen) == STEPS
    for k in range(1, STEPS + 1):
        q = seen[k - 1]["body_q"]
        for b, name in enumerate(g1.body_names):
            ent = data[f"{w}/humanoid/{name}"]
            np.testing.assert_allclose(ent.latest_at("Transform3D:translation", k)[0], q[b, :3], atol=1e-6)
            np.testing.assert_allclose(ent.latest_at("Transform3D:quaternion", k)[0], q[b, 3:], atol=1e-6)
            touching = seen[k - 1]["contact"][b] > 0.5
            colour = tuple(rl.unpack_rgba(ent.latest_at("Mesh3D:albedo_factor" if len(np.flatnonzero(body == b))
                                                        else "Ellipsoids3D:colors", k))[0])
            assert colour in ((S.contact_on, S.contact_off) if touching else (S.contact_free,)), (name, k, colour)


def _check_ghost(data: dict, view, g1) -> None:
    """The ghost: the 20 key links, each at the clip's keyIndex body (xy x 0.75) of the frame the env tracks."""
    w = "/world/env_0"
    ghost = sorted(p.rsplit("/", 1)[-1] for p in data if p.startswith(f"{w}/reference/"))
    assert ghost == sorted(KEY_LINKS)
    assert [g1.body_names[i] for i in g1.key_body_ids] == list(KEY_LINKS)
    record = view.record
    clips = {c.name: c for c in load_clips(None).clips}
    clip = clips[record.clip_names[int(record.state["clip"][0, 0])]]
    s = np.array([0.75, 0.75, 1.0])
    for k in (0, 3, STEPS):
        f = int(record.state["clip_frame"][k, 0])
        assert f == k  # the eval mode starts on the clip's first frame, one clip frame per control step
        for name, c in zip(KEY_LINKS, KEY_INDEX):
            ent = data[f"{w}/reference/{name}"]
            np.testing.assert_allclose(ent.latest_at("Transform3D:translation", k)[0], clip.body_pos[f, c].numpy() * s,
                                       atol=1e-5)
            np.testing.assert_allclose(ent.latest_at("Transform3D:quaternion", k)[0], clip.body_quat[f, c].numpy(), atol=1e-6)


@pytest.mark.slow  # a G1 env (~35 s on the 2-core CPU)
def test_a_g1_teacher_view_draws_the_g1_and_its_key_body_ghost(teacher_view, g1):
    data, view, seen = teacher_view["data"], teacher_view["view"], teacher_view["seen"]
    _check_humanoid(data, view, seen, g1)
    _check_ghost(data, view, g1)
    assert "/camera/env_0/depth" in data and "/world/env_0/object" in data
    _, strips = data["/world/env_0/ig"].temporal["LineStrips3D:strips"]
    assert np.stack(strips[STEPS]).shape == (59, 2, 3)  # one interaction-graph line per link


@pytest.mark.slow  # a G1 student env with the camera (~20 s)
def test_a_g1_student_view_draws_the_g1(g1, assets_dir, tmp_path):
    """The student path (view_student_policy, as ``dreamwarp view`` of a train-student checkpoint) on the G1."""
    from dreamwarp.learn.runners.student import StudentRunConfig, resolve_config
    from dreamwarp.models.student_policy import StudentPolicy
    from dreamwarp.models.world_model import WorldModel
    from dreamwarp.viz import student_rollout as sr
    from dreamwarp.viz.rollout_view import log_rollout

    teacher = TeacherRunConfig(object_name="box", robot="g1", assets=str(assets_dir))
    cfg = resolve_config(StudentRunConfig.from_preset("tiny", teachers=["g1/model_000001.pt"]), [teacher])
    torch.manual_seed(0)
    policy, model = StudentPolicy(cfg.policy).eval(), WorldModel(cfg.wm_config).eval()
    seen: list = []
    make_env = sr.student_env

    def spy_env(*args, **kwargs):
        env = make_env(*args, **kwargs)
        _spy_env(env, seen)
        return env

    mp = pytest.MonkeyPatch()
    mp.setattr(sr, "student_env", spy_env)
    try:
        view = sr.view_student_policy(policy, model, dataclasses.replace(cfg, device="cpu"), steps=STEPS)
    finally:
        mp.undo()
    path = tmp_path / "student.rrd"
    rec = rl.open_recording("dreamwarp_test", out=path)
    log_rollout(rec, view.record, object_mesh=view.env.asset.mesh, extras=view.extras)
    rl.close_recording(rec)
    data = rl.read_rrd(path)
    _check_humanoid(data, view, seen, g1)
    _check_ghost(data, view, g1)
    assert "/world/env_0/predicted_object" in data


def test_the_handless_g1_is_drawn_with_its_mjcf_primitives(assets_dir):
    """g1-nohands (MJCF primitives): a link's mesh spans its geoms as the MJCF writes them (read here with
    ElementTree): the foot box pos +- size, the shin capsule's segment + radius; a link without geoms is the spec's
    2 cm sphere; one shape per link."""
    import xml.etree.ElementTree as ET

    from dreamwarp.assets.robots import get_robot

    robot = get_robot("g1-nohands", assets_dir)
    shapes = rl.humanoid_shapes(robot)
    assert [s.name for s in shapes] == list(robot.body_names)
    bodies = {b.get("name"): b for b in ET.parse(assets_dir / "g1" / "g1_29dof_no_mesh.xml").getroot().iter("body")}
    by_name = {s.name: s for s in shapes}
    foot = bodies["left_ankle_roll_link"].find("geom")
    pos, size = (np.array([float(v) for v in foot.get(k).split()]) for k in ("pos", "size"))
    v = by_name["left_ankle_roll_link"].vertices
    np.testing.assert_allclose([v.min(0), v.max(0)], [pos - size, pos + size], atol=1e-6)
    shin = bodies["left_knee_link"].find("geom")
    ends, r = np.array([float(x) for x in shin.get("fromto").split()]).reshape(2, 3), float(shin.get("size"))
    v = by_name["left_knee_link"].vertices
    np.testing.assert_allclose([v.min(0), v.max(0)], [ends.min(0) - r, ends.max(0) + r], atol=1e-3)
    for name, b in bodies.items():
        if name in by_name and b.find("geom") is None:
            assert by_name[name].kind == "sphere" and by_name[name].radius == pytest.approx(0.02)
