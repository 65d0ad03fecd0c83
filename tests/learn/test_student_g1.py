# SPDX-License-Identifier: MIT
"""The G1 as the student's robot (docs/training.md#the-students-robot): the student follows its teachers' robot (refusing teachers of two
robots and a ``--robot`` other than theirs), its env is the G1's with the camera on ``d435_link``, and the policy's
and the world model's sizes are the G1's; a tiny G1 student trains from a tiny G1 teacher run, evaluates, views, and
the teacher's recordings carry the G1's sizes.

Sizes are counted here from the spec's body, DoF and key-body counts (docs/task.md#student-observation), not with
the package's size functions; the camera pose is recomputed from the simulator's body transform of the link named
``d435_link`` (found by its Newton label) and the configured offset and jitter. Skips without ../shared (the G1's
asset is not in git)."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # helpers of the student-run tests (import-mode=importlib)
from test_student_run import _short_clips  # noqa: E402

from dreamwarp.assets.robot import default_robot
from dreamwarp.cli import main
from dreamwarp.config_io import config_from_dict, config_to_dict
from dreamwarp.errors import UserError
from dreamwarp.learn.runners import student as sr
from dreamwarp.learn.runners.checkpoint import (
    checkpoint_path,
    save_checkpoint,
    save_config,
)
from dreamwarp.learn.runners.student import StudentRunConfig, resolve_config
from dreamwarp.learn.runners.teacher import TeacherRunConfig, make_policy

pytestmark = pytest.mark.usefixtures("one_torch_thread")

N = 2


@pytest.fixture(scope="module")
def g1(assets_dir):
    from dreamwarp.assets.robots import get_robot

    return get_robot("g1", assets_dir)


def _sizes(robot) -> dict[str, int]:
    """Group widths counted from the spec: proprio = root 3 + 4, joints 2 D, bodies 13 B, contacts B; goal = 2
    horizons x (root 3 + 4, key bodies 3 K, object 3 + 4); privileged = object 13, IG 3 B, contact 1."""
    b, d, k = robot.num_bodies, robot.num_dofs, len(robot.key_body_ids)
    return {"proprio": 7 + 2 * d + 13 * b + b, "goal": 2 * (7 + 3 * k + 7), "privileged": 13 + 3 * b + 1, "action": d}


def _small(teachers: list[str], **overrides) -> StudentRunConfig:
    """The tiny preset shrunk to 2 envs x 4 steps and small networks, a checkpoint per iteration."""
    sizes = {"num_envs": N, "iterations": 2, "save_interval": 1, "episode_length": 12, **overrides}
    cfg = StudentRunConfig.from_preset("tiny", teachers=teachers, **sizes)
    a = cfg.algorithm
    alg = dataclasses.replace(a, ppo=dataclasses.replace(a.ppo, horizon=4, minibatch_size=8, mini_epochs=1),
                              rl=dataclasses.replace(a.rl, warmup=1, ramp=1), wm=dataclasses.replace(a.wm, warmup_env_steps=8))
    pol = cfg.policy.replace(prop_hidden=(32,), token_dim=32, heads=2, ff_dim=32, layers=1, actor_hidden=(32,),
                             critic_hidden=(32,))
    return dataclasses.replace(cfg, algorithm=alg, policy=pol)


def _g1_teacher_cfg(assets_dir) -> TeacherRunConfig:
    return TeacherRunConfig(object_name="box", robot="g1", assets=str(assets_dir))


# ------------------------------------------------------------------ config (no env)
def test_the_student_sizes_are_the_g1s(g1, assets_dir):
    cfg = resolve_config(_small(["g1/model_000001.pt"]), [_g1_teacher_cfg(assets_dir)])
    want = _sizes(g1)
    assert cfg.robot == "g1" and want["action"] == 43
    p, w = cfg.policy, cfg.wm_config
    assert (p.proprio_dim, p.goal_dim, p.action_dim) == (want["proprio"], want["goal"], want["action"])
    assert p.goal_per_horizon - p.goal_object_start == 7  # the object's pose closes each horizon
    assert (w.prop_dim, w.action_dim, w.image_shape) == (want["proprio"] + want["goal"], want["action"], (2, 32, 32))
    assert (w.heads.ig_dim, w.heads.privileged_dim) == (3 * g1.num_bodies, want["privileged"])
    assert resolve_config(cfg, [_g1_teacher_cfg(assets_dir)]) == cfg  # idempotent (a resume resolves to itself)
    policy = sr.build_policy(cfg)
    obs = torch.zeros(3, policy.obs_dim)
    assert policy.obs_dim == want["proprio"] + want["goal"] + p.latent_dim + p.pred_dim
    assert policy.act(obs, deterministic=True).mu.shape == (3, 43)
    direct = resolve_config(_small(["g1/model_000001.pt"], features="cnn"), [_g1_teacher_cfg(assets_dir)])
    assert (direct.policy.proprio_dim, direct.policy.goal_dim, direct.policy.action_dim) == \
        (want["proprio"], want["goal"], 43)
    # a world model of SMPL-X's sizes does not fit the G1's student env
    with pytest.raises(UserError, match=f"robot {g1.name}: prop_dim 1195 \\(the env gives {want['proprio'] + want['goal']}\\)"):
        sr.check_world_model(sr.new_world_model_config("tiny"), "wm", g1)


def test_teachers_of_two_robots_and_another_robot_are_refused(assets_dir):
    smplx = TeacherRunConfig(object_name="chair")
    with pytest.raises(UserError, match=r"different robots: runs/g1/model_000001.pt \(robot g1\), "
                                        r"runs/smplx/model_000001.pt \(robot smplx\)"):
        resolve_config(StudentRunConfig(teachers=["runs/g1/model_000001.pt", "runs/smplx/model_000001.pt"]),
                       [_g1_teacher_cfg(assets_dir), smplx])
    with pytest.raises(UserError, match=r"--robot g1: the teacher \(t.pt\) was trained on robot smplx"):
        resolve_config(StudentRunConfig(teachers=["t.pt"], robot="g1"), [smplx])
    assert resolve_config(StudentRunConfig(teachers=["t.pt"], robot="smplx"), [smplx]).robot == "smplx"
    with pytest.raises(ValueError, match="robot must be one of"):
        StudentRunConfig(robot="h1")
    # a config.json from before the field (no "robot") reads as None and builds SMPL-X
    old = config_to_dict(StudentRunConfig())
    del old["robot"]
    assert config_from_dict(StudentRunConfig, old).robot is None
    assert sr.student_robot(config_from_dict(StudentRunConfig, old)).name == default_robot().name


def test_bench_students_untrained_teacher_is_of_the_robot(g1, assets_dir, tmp_path):
    from dreamwarp.commands._bench_student import _teacher
    from dreamwarp.learn.runners.teacher import load_teacher

    policy, cfg = load_teacher(_teacher("tiny", None, tmp_path, "g1", str(assets_dir)))
    assert cfg.robot == "g1" and policy.action_dim == g1.num_dofs == 43
    assert resolve_config(StudentRunConfig(teachers=["t.pt"]), [cfg]).policy.action_dim == 43


def test_train_student_refuses_a_robot_flag_other_than_the_teachers(tmp_path, capsys):
    teacher = tmp_path / "teacher"  # an untrained SMPL-X teacher network saved as a one-checkpoint run (no env)
    cfg = TeacherRunConfig.from_preset("tiny", object_name="box")
    save_config(teacher, cfg)
    save_checkpoint(checkpoint_path(teacher, 0), {"iteration": 0, "algorithm": {"policy": make_policy(cfg).state_dict()},
                                                  "config": None})
    out = tmp_path / "student"
    assert main(["train-student", "--teacher", str(teacher), "--robot", "g1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--robot g1" in err and "trained on robot smplx" in err and err.count("\n") == 1
    assert not (out / "config.json").exists()


# ------------------------------------------------------------------ the G1 student env (CPU)
def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> rotation matrix [3, 3]."""
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _camera_check(env, g1) -> None:
    """The rendered camera poses [N] are the d435_link's simulated transform times the configured offset, pitch and
    each world's jitter (numpy rotation matrices; the link found by its Newton label)."""
    model = env.sim.model
    labels = list(model.body_label)
    ids = [i for i, name in enumerate(labels) if name.rsplit("/", 1)[-1] == "d435_link"]
    assert len(ids) == N, labels[:70]
    worlds = model.body_world.numpy()[ids]
    assert sorted(worlds.tolist()) == list(range(N))
    body_q = env.sim.state_0.body_q.numpy()
    cam_xf = env.camera.camera_xf.numpy()
    overrides = dict(dict(g1.config_overrides)["DepthCameraConfig"])  # the G1's camera settings in its spec
    offset, pitch = np.asarray(overrides["offset"], dtype=np.float64), float(overrides["pitch_rad"])
    assert env.camera.cfg.offset == tuple(overrides["offset"]) and env.camera.cfg.pitch_rad == pitch
    jit_off, jit_pitch = env.camera.jitter_offset.double().numpy(), env.camera.jitter_pitch.double().numpy()
    assert np.abs(jit_off).max() > 0  # the jitter is on: the check below is not the link's pose itself
    for i, w in zip(ids, worlds):
        r_body = _quat_to_matrix(body_q[i, 3:7].astype(np.float64))
        want_pos = body_q[i, :3] + r_body @ (offset + jit_off[w])
        want_rot = r_body @ _rot_y(pitch + jit_pitch[w])
        assert np.allclose(cam_xf[w, :3], want_pos, atol=1e-5)
        assert np.allclose(_quat_to_matrix(cam_xf[w, 3:7].astype(np.float64)), want_rot, atol=1e-5)
    # and the spec's mount is that link: the simulator's body pose of camera_mount_body is the labelled link's
    s = env.sim.state
    b = g1.camera_mount_body
    assert np.allclose(s.body_pos[:, b].numpy(), body_q[ids, :3][np.argsort(worlds)], atol=1e-6)


@pytest.mark.slow
def test_the_g1_student_env_and_its_camera(g1, assets_dir):
    cfg = resolve_config(_small(["g1/model_000001.pt"]), [_g1_teacher_cfg(assets_dir)])
    env = sr.make_train_env(cfg, [_g1_teacher_cfg(assets_dir)])
    assert env.robot.name == g1.name and env.num_actions == 43
    obs = env.reset()
    want = _sizes(g1)
    from dreamwarp.tasks.teacher_observation import TeacherObsConfig, teacher_obs_dim

    assert obs["proprio"].shape == (N, want["proprio"]) and obs["goal"].shape == (N, want["goal"])
    assert obs["privileged"].shape == (N, want["privileged"]) and obs["image"].shape == (N, 2, 32, 32)
    assert obs["teacher"].shape == (N, teacher_obs_dim(TeacherObsConfig().for_robot(g1)))
    _camera_check(env, g1)
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(N, 43, generator=gen) * 0.2 - 0.1
    for _ in range(3):  # the camera follows the moving link
        obs, *_ = env.step(actions, psi_eligible=torch.ones(N, dtype=torch.bool))
    _camera_check(env, g1)
    assert torch.isfinite(obs["image"]).all()


# ------------------------------------------------------------------ whole stages (minutes: long)
@pytest.fixture(scope="module")
def g1_teacher_run(tmp_path_factory, assets_dir, tiny_teacher_config) -> Path:
    """A tiny G1 teacher run of one iteration (2 envs, horizon 4)."""
    from dreamwarp.learn.runners.teacher import train_teacher

    out = tmp_path_factory.mktemp("g1_teacher") / "box"
    train_teacher(tiny_teacher_config("box", robot="g1", assets=str(assets_dir), iterations=1), out)
    return out


@pytest.mark.long
def test_a_tiny_g1_student_trains_evaluates_and_views(g1, g1_teacher_run, tmp_path, monkeypatch):
    from dreamwarp.eval.evaluate import evaluate_checkpoint
    from dreamwarp.learn.runners.student import load_student, train_student
    from dreamwarp.viz.student_rollout import view_student

    teacher = str(g1_teacher_run / "model_000001.pt")
    out = tmp_path / "student"
    runner = train_student(_small([teacher]), out)
    assert len(runner.history) == 2 and runner.env.robot.name == g1.name
    assert json.loads((out / "config.json").read_text())["robot"] == "g1"
    policy, model, cfg = load_student(out / "model_000002.pt")
    want = _sizes(g1)
    assert cfg.robot == "g1" and policy.action_dim == 43 and model.cfg.prop_dim == want["proprio"] + want["goal"]
    built = []
    make_env = sr.make_env

    def spy(*args, **kwargs):
        env = make_env(*args, **kwargs)
        built.append(env)
        return env

    monkeypatch.setattr(sr, "make_env", spy)
    clips = _short_clips(tmp_path / "clips")
    report = evaluate_checkpoint(str(out / "model_000002.pt"), data=str(clips))
    assert [e.robot.name for e in built] == [g1.name] and built[0].camera.cfg.mount_body == g1.camera_mount_body
    assert report.env_steps > 0 and len(report.results) == 2
    assert all(np.isfinite(r.human_error_cm) for r in report.results)
    view = view_student(out / "model_000002.pt", data=str(clips), steps=3, reconstruction=False)
    assert view.env.robot.name == g1.name and view.record.frames == 4


@pytest.mark.long
def test_a_g1_teachers_recording_carries_the_g1_sizes(g1, g1_teacher_run, tmp_path):
    from dreamwarp.learn.rollouts.file import RolloutReader
    from dreamwarp.learn.rollouts.record import record_teacher_rollouts
    from dreamwarp.learn.world_model.run import resolve_config as wm_resolve

    rec = tmp_path / "rollouts"
    record_teacher_rollouts(g1_teacher_run / "model_000001.pt", rec, steps=3, num_envs=N)
    reader = RolloutReader(rec)
    want = _sizes(g1)
    assert reader.dims["prop"] == want["proprio"] + want["goal"] and reader.dims["action"] == 43
    assert reader.dims["ig"] == 3 * g1.num_bodies
    wm = wm_resolve("tiny", reader, False, None)  # train-wm's config of these rollouts fits the G1's student env
    sr.check_world_model(wm, "the G1 recording's world model", g1)
