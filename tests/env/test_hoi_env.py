# SPDX-License-Identifier: MIT
"""HoiEnv on the CPU: observation groups, camera images, terminations, masked auto-reset, no host sync.

The reward, observation and termination values of a full step are checked against an independent
model in test_hoi_env_reference.py; here the env's bookkeeping around them."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.data.clip import ClipError
from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.student_observation import PRIVILEGED_DIM, PROPRIO_DIM
from dreamwarp.tasks.teacher_observation import teacher_obs_dim
from dreamwarp.tasks.terminations import TerminationConfig

N = 3


@pytest.fixture(scope="module")
def env() -> HoiEnv:
    return HoiEnv(HoiEnvConfig(num_envs=N, object_name="box", camera=True), load_clips(None).clips)


def test_groups_shapes_and_reference_start(env):
    obs = env.reset()
    assert obs["teacher"].shape == (N, teacher_obs_dim()) == (N, 3198)
    assert obs["proprio"].shape == (N, PROPRIO_DIM) and obs["goal"].shape == (N, 154)
    assert obs["privileged"].shape == (N, PRIVILEGED_DIM) and obs["image"].shape == (N, 2, 32, 32)
    assert all(torch.isfinite(v).all() for v in obs.values())
    # RSI: the humanoid starts exactly on its clip's reference frame ``progress``
    ref = env.motion.reference(env.clip, env.progress, (0,))
    assert torch.allclose(env.sim.state.body_pos, ref.body_pos[:, 0], atol=2e-3)
    # the privileged group's object state is the simulator's object pose
    assert torch.allclose(obs["privileged"][:, :3], env.sim.state.obj_pos)


def test_step_reward_terms_and_progress(env):
    env.reset()
    p0 = env.progress.clone()
    obs, r, term, trunc, info = env.step(torch.zeros(N, 153))
    assert r.shape == (N,) and torch.all((r >= 0) & (r <= 1))
    assert set(info["reward_terms"]) >= {"p", "r", "energy_h", "b", "op", "or", "opv", "energy_o", "o", "ig", "cg_hand",
                                         "cg_other", "cg_all", "energy_c", "cg"}
    assert torch.equal(env.progress[~(term | trunc)], (p0 + 1)[~(term | trunc)])
    assert torch.equal(info["progress"], p0 + 1) and torch.equal(info["episode_length"], torch.ones(N, dtype=torch.long))
    torch.testing.assert_close(info["episode_return"], r)
    assert set(info["termination_reasons"]) >= {"fall", "key_body", "object", "ig", "hand_contact", "clip_end", "rollout_end"}
    assert not torch.any(term & trunc)


def _expected_image(camera) -> torch.Tensor:
    """G.5 post-processing of the camera's full-size depth and segmentation, resized as torchvision does."""
    import torch.nn.functional as F

    z = camera.depth_raw
    depth = torch.where(z < 0.15, torch.zeros_like(z), z.clamp(max=2.0) / 2.0)
    mask = (camera.seg_raw >= 2).float()
    return F.interpolate(torch.stack([depth, mask], 1), size=(32, 32), mode="bilinear", align_corners=False, antialias=True)


def test_image_group_is_the_current_render(env):
    """The image is (depth, object mask) of the state the step ended in, not a stale or pre-step render."""
    obs0 = env.reset()
    img0 = obs0["image"].clone()
    torch.testing.assert_close(img0, _expected_image(env.camera), atol=1e-5, rtol=0)
    assert (img0[:, 1] > 0).any() and (img0[:, 1] == 0).any()  # the box is in view, not everywhere
    assert img0[:, 0].min() >= 0 and img0[:, 0].max() <= 1 + 1e-6  # G.5 depth in [0, 1] (resize rounding)
    assert torch.all(img0[:, 0, -1].mean(-1) < img0[:, 0, 0].mean(-1) - 0.2)  # the ground below is nearer than the view ahead
    obs, *_ = env.step(0.5 * torch.ones(N, 153))
    torch.testing.assert_close(obs["image"], _expected_image(env.camera), atol=1e-5, rtol=0)
    assert not torch.equal(obs["image"], img0)  # the humanoid moved, so did its pelvis camera
    again = env.camera.render(env.sim.state_0.body_q).clone()
    torch.testing.assert_close(obs["image"], again)  # rendering the current state again gives the same image


def test_step_makes_no_host_sync(env, no_host_sync):
    env.reset()
    env.step(torch.zeros(N, 153))
    with no_host_sync():
        env.step(torch.zeros(N, 153))


def test_steps_with_resets_and_camera_make_no_host_sync(no_host_sync):
    """The CPU twin of tests/tasks/test_hoi_env_cuda.py: failures reset worlds inside the guarded steps."""
    env = HoiEnv(HoiEnvConfig(num_envs=4, object_name="box", camera=True, terminations=TerminationConfig(key_body_error=0.05)),
                 load_clips(None).clips)
    env.reset()
    g = torch.Generator().manual_seed(0)
    env.step(0.3 * torch.randn(4, 153, generator=g))
    dones = torch.zeros(())
    with no_host_sync():
        for _ in range(4):
            _, _, term, trunc, _ = env.step(0.3 * torch.randn(4, 153, generator=g))
            dones += (term | trunc).sum()
    assert int(dones) > 0


def test_failures_reset_in_place_and_keep_final_obs():
    cfg = HoiEnvConfig(num_envs=2, object_name="box", terminations=TerminationConfig(termination_height=5.0))
    env = HoiEnv(cfg, load_clips(None).clips)  # every step after progress 1 is a "fall"
    env.reset()
    env.step(torch.zeros(2, 153))
    before = env.sim.state.root_pos.clone()
    obs, r, term, trunc, info = env.step(torch.zeros(2, 153))
    assert torch.all(term) and torch.all(info["termination_reasons"]["fall"]) and not torch.any(trunc)
    # the returned observation is the reset one, the final one is in info
    assert not torch.allclose(obs["teacher"], info["final_obs"]["teacher"])
    assert torch.equal(env.progress, env.start)  # fresh episodes
    assert torch.all(env.episode_length == 0)
    assert info["episode_length"].tolist() == [2, 2]
    ref = env.motion.reference(env.clip, env.progress, (0,))
    s = env.sim.state
    torch.testing.assert_close(s.root_pos, ref.root_pos[:, 0], atol=1e-5, rtol=0)  # the simulator was moved there
    torch.testing.assert_close(s.joint_q, ref.joint_q[:, 0], atol=1e-4, rtol=0)
    assert torch.allclose(s.body_pos, ref.body_pos[:, 0], atol=2e-3)
    # the proprio observations: the returned one is the reset state, the final one the state that fell
    torch.testing.assert_close(obs["proprio"][:, :3], s.root_pos)
    final_root = info["final_obs"]["proprio"][:, :3]
    assert (final_root - s.root_pos).norm(dim=-1).min() > 1e-3 and not torch.allclose(final_root, before)


def test_timeout_is_not_a_failure():
    cfg = HoiEnvConfig(num_envs=2, object_name="box", terminations=TerminationConfig(rollout_length=3, early_termination=False))
    env = HoiEnv(cfg, load_clips(None).clips)
    env.reset()
    out = [env.step(torch.zeros(2, 153)) for _ in range(2)]
    _, _, term, trunc, _ = out[-1]
    assert torch.all(trunc) and not torch.any(term)


def test_object_choice_is_checked():
    with pytest.raises(ClipError, match=r"several objects \['box', 'chair'\]: choose one"):
        HoiEnv(HoiEnvConfig(num_envs=1), load_clips(None).clips)  # box and chair clips: which one?
    with pytest.raises(ClipError, match="no clip of object 'table'"):
        HoiEnv(HoiEnvConfig(num_envs=1, object_name="table"), load_clips(None).clips)


def test_residual_actions_target_the_next_reference_frame():
    """action_mode="residual": PD targets = the clip's hinge angles at the frame stepped to + k x B.5 scale x a."""
    clips = load_clips(None).clips
    env = HoiEnv(HoiEnvConfig(num_envs=2, object_name="box", action_mode="residual", residual_scale=0.5, groups=("teacher",)), clips)
    env.reset()
    clip, frame = env.clip.clone(), env.progress.clone()
    a = torch.zeros(2, 153)
    a[:, 7] = 0.5
    env.step(a)
    expect = env.motion.data["joint_q"][clip, frame + 1].clone()
    expect[:, 7] += 0.5 * 0.5 * env.action_term.map.scale[7]
    torch.testing.assert_close(env.sim.targets, expect)
    # absolute mode (B.5): zero actions target the offsets (all zero with the reference's quirks)
    env_abs = HoiEnv(HoiEnvConfig(num_envs=2, object_name="box", groups=("teacher",)), clips)
    env_abs.reset()
    env_abs.step(torch.zeros(2, 153))
    assert torch.equal(env_abs.sim.targets, env_abs.action_term.map.offset.expand(2, -1))


def test_unknown_action_mode_is_rejected():
    with pytest.raises(ValueError, match="action_mode"):
        HoiEnvConfig(action_mode="delta")
    with pytest.raises(ValueError, match="residual_scale"):
        HoiEnvConfig(action_mode="residual", residual_scale=0.0)
