# SPDX-License-Identifier: MIT
"""A student's rollout in Rerun (dreamwarp view of a train-student checkpoint): the recording read back and compared
with a world-model filter the test runs itself on the observations the student was given."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dreamwarp.learn.runners.student import StudentRunConfig, resolve_config
from dreamwarp.learn.runners.teacher import load_teacher
from dreamwarp.learn.world_model.filter import WorldModelFilter
from dreamwarp.models.student_policy import StudentPolicy
from dreamwarp.models.world_model import WorldModel
from dreamwarp.viz import rerun_log as rl
from dreamwarp.viz import student_rollout as sr
from dreamwarp.viz.rollout_view import log_rollout, rollout_blueprint

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.slow]  # a HoiEnv with the camera (~20 s)
STEPS = 6


def _student(teacher_ckpt):
    """An untrained tiny student of the shared tiny teacher; its world model filters with the posterior mode, so the
    test's own filter gives the same latents."""
    _, tcfg = load_teacher(teacher_ckpt)
    cfg = resolve_config(StudentRunConfig.from_preset("tiny", teachers=[str(teacher_ckpt)]), [tcfg])
    wm = cfg.wm_config
    wm = dataclasses.replace(wm, replay=dataclasses.replace(wm.replay, filter_sample=False))
    cfg = dataclasses.replace(cfg, wm_config=wm)
    torch.manual_seed(0)
    return StudentPolicy(cfg.policy).eval(), WorldModel(wm).eval(), cfg


@pytest.fixture(scope="module")
def captured(tiny_teacher_run, tmp_path_factory):
    policy, model, cfg = _student(tiny_teacher_run / "model_000001.pt")
    seen = []
    observe = sr.ObservingStudent.observe

    def spy(self, obs):  # what the student is given at each frame, and the simulator's object then
        s = self.env.sim.state
        seen.append({"proprio": obs["proprio"].clone(), "goal": obs["goal"].clone(), "image": obs["image"].clone(),
                     "obj_pos": s.obj_pos.clone(), "obj_contact": self.env.contacts.object_contact[:, 0].clone()})
        return observe(self, obs)

    mp = pytest.MonkeyPatch()
    mp.setattr(sr.ObservingStudent, "observe", spy)
    try:
        view = sr.view_student_policy(policy, model, cfg, num_envs=2, steps=STEPS)
    finally:
        mp.undo()
    path = tmp_path_factory.mktemp("student_view") / "student.rrd"
    rec = rl.open_recording("dreamwarp_test", out=path)
    rec.send_blueprint(rollout_blueprint(2, extras=view.extras, fps=view.record.fps))
    log_rollout(rec, view.record, object_mesh=view.env.asset.mesh, extras=view.extras)
    rl.close_recording(rec)
    return {"view": view, "seen": seen, "data": rl.read_rrd(path), "policy": policy, "model": model}


def _reference(policy, model, seen):
    """The filter and policy run by hand: phi, the head predictions and the reconstruction at every frame."""
    n = seen[0]["proprio"].shape[0]
    filt = WorldModelFilter(model, n, sample=False)
    prev = torch.zeros(n, policy.cfg.action_dim)
    first = torch.ones(n, dtype=torch.bool)
    out = []
    with torch.no_grad():
        for s in seen:
            phi = filt.step(torch.cat([s["proprio"], s["goal"]], -1), s["image"], prev, first)
            mu = policy.mu(policy.pack(s["proprio"], s["goal"], phi))
            recon = model.decoder.predict_image(model.rssm.features(filt.state)).clamp(0, 1)
            out.append({"obj": filt.predictions["obj_state"][:, :7].clone(), "contact": filt.predictions["contact"][:, 0].clone(),
                        "recon": recon})
            prev, first = mu.clamp(-1, 1), torch.zeros_like(first)
    return out


def test_the_student_sees_and_predicts_what_the_recording_shows(captured):
    view, seen, data = captured["view"], captured["seen"], captured["data"]
    rec = view.record
    assert len(seen) >= rec.frames  # one observation filtered per frame (frame 0 = the reset)
    ref = _reference(captured["policy"], captured["model"], seen)
    for i in range(2):
        for p in ("predicted_object", "object", "humanoid/Pelvis"):
            assert f"/world/env_{i}/{p}" in data, p
        for p in ("depth", "object_mask", "segmentation", "reconstructed_depth", "reconstructed_object_mask"):
            assert f"/camera/env_{i}/{p}" in data, p
        series = data[f"/plots/env_{i}/world_model"]
        assert series.static["SeriesLines:names"] == [f"{n} (env {i})" for n in sr.WM_SERIES]
        frames, rows = series.temporal["Scalars:scalars"]
        assert frames.tolist() == list(range(int(rec.last_frame[i]) + 1))
        for k in frames.tolist():
            pos, quat = ref[k]["obj"][i, :3], ref[k]["obj"][i, 3:7]
            quat = quat / quat.norm()
            pred = data[f"/world/env_{i}/predicted_object"]
            np.testing.assert_allclose(pred.latest_at("Transform3D:translation", k)[0], pos.numpy(), rtol=1e-5, atol=1e-5)
            err = float((pos - seen[k]["obj_pos"][i]).norm())
            np.testing.assert_allclose(rows[k], [err, float(ref[k]["contact"][i]), float(seen[k]["obj_contact"][i])],
                                       rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(np.asarray(rec.extras["predicted_object"][k, i, 3:]), quat.numpy(), atol=1e-5)
            # the images the student was given, and the world model's reconstruction of them
            _, depth = data[f"/camera/env_{i}/depth"].temporal["DepthImage:buffer"]
            np.testing.assert_array_equal(np.asarray(depth[k][0], np.uint8).view(np.float32).reshape(32, 32),
                                          seen[k]["image"][i, 0].numpy())
            _, recon = data[f"/camera/env_{i}/reconstructed_depth"].temporal["DepthImage:buffer"]
            np.testing.assert_allclose(np.asarray(recon[k][0], np.uint8).view(np.float32).reshape(32, 32),
                                       ref[k]["recon"][i, 0].numpy(), atol=1e-5)
            _, mask = data[f"/camera/env_{i}/reconstructed_object_mask"].temporal["Image:buffer"]
            np.testing.assert_allclose(np.asarray(mask[k][0], np.uint8).view(np.float32).reshape(32, 32),
                                       ref[k]["recon"][i, 1].numpy(), atol=1e-5)
    assert data["/camera/env_0/reconstructed_depth"].static["DepthImage:meter"][0] == pytest.approx(rec.depth_meter)
