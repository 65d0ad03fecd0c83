# SPDX-License-Identifier: MIT
"""HoiEnv.set_clips restores a freshly built env's state (HoiEnv.restore_fresh_state): an env stepped through
failures and auto-resets, then put on clips, observes, steps, resets and rewards as a new env of the same config put
on the same clips, given the same actions (what lets evaluate_policy run its batches in one env)."""

from __future__ import annotations

from typing import Any

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

N = 2


def _env(camera: bool) -> HoiEnv:
    # a low key-body threshold makes envs fail (and auto-reset: RSI draws, camera jitter redraws) within a few steps
    cfg = HoiEnvConfig(num_envs=N, object_name="box", camera=camera, seed=3, terminations=TerminationConfig(key_body_error=0.05))
    return HoiEnv(cfg, load_clips(None).clips)


def _assert_same(a: Any, b: Any, what: str) -> None:
    """Tensors (bool/long exactly, floats within float noise) and dicts of them, recursively."""
    if isinstance(a, dict):
        assert list(a) == list(b), what
        for k in a:
            _assert_same(a[k], b[k], f"{what}[{k}]")
    else:
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5, msg=what)


@pytest.mark.parametrize("camera", [False, True])
def test_a_stepped_env_after_set_clips_steps_as_a_fresh_one(camera):
    used, fresh = _env(camera), _env(camera)
    g = torch.Generator().manual_seed(0)
    used.reset()
    resets = 0
    for i in range(10):
        _, _, te, tr, _ = used.step((0.3 if i < 7 else 0.02) * torch.randn(N, used.num_actions, generator=g))
        resets += int((te | tr).sum())
    assert resets >= 1  # the reset generator and the PSI history moved (and the camera jitter, on)
    assert float(used.contacts.body_contact_any.sum()) > 0  # the last step's contacts: a new env has none
    if camera:
        assert not torch.allclose(used.camera.jitter_pitch, fresh.camera.jitter_pitch)
    # PSI slots as a trained curriculum leaves them (filled slot states, scores above the sampling floor)
    used.psi.states[:, 1:] = used.psi.states[:, :1].roll(5, dims=2)
    used.psi.ref_reward[:, 1:] = 0.9

    ids = torch.tensor([1, 0])
    obs_u, obs_f = used.set_clips(ids), fresh.set_clips(ids)
    assert float(fresh.contacts.body_contact_any.abs().sum()) == 0.0  # no physics step yet: no contacts
    _assert_same(obs_u, obs_f, "set_clips obs")
    _assert_same(used.psi.states, fresh.psi.states, "psi states")
    _assert_same(used.psi.ref_reward, fresh.psi.ref_reward, "psi scores")
    _assert_same(used.psi.history, fresh.psi.history, "psi history")  # rewritten before read, but a new env's zeros
    if camera:
        _assert_same(used.camera.jitter_state(), fresh.camera.jitter_state(), "camera jitter")

    ended = 0
    for step in range(8):  # with auto-reset: the resets inside draw clips, frames, slots and jitter from restored RNGs
        a = 0.3 * torch.randn(N, used.num_actions, generator=g)
        out_u, out_f = used.step(a), fresh.step(a)
        for name, x, y in zip(("obs", "reward", "terminated", "truncated", "info"), out_u, out_f):
            _assert_same(x, y, f"step {step} {name}")
        ended += int((out_f[2] | out_f[3]).sum())
    assert ended >= 1  # the compared steps held resets
    for k in ("root_pos", "joint_q", "obj_pos"):  # the envs stayed in lockstep
        torch.testing.assert_close(getattr(used.sim.state, k), getattr(fresh.sim.state, k), rtol=1e-5, atol=1e-5)


def test_set_clips_places_the_given_camera_jitter_and_refuses_a_wrong_one():
    env = _env(camera=True)
    drawn = env.camera.jitter_state()
    off, pitch = torch.tensor([[0.01, -0.02, 0.03]]), torch.tensor([0.05])
    env.set_clips(torch.tensor([0, 1]), camera_jitter=(off, pitch))
    torch.testing.assert_close(env.camera.jitter_offset, torch.cat([off, drawn["jitter_offset"][1:]]))
    torch.testing.assert_close(env.camera.jitter_pitch, torch.cat([pitch, drawn["jitter_pitch"][1:]]))
    with pytest.raises(ValueError, match=r"camera_jitter must be \(offset \[K, 3\], pitch \[K\]\) with K <= 2"):
        env.set_clips(torch.tensor([0, 1]), camera_jitter=(torch.zeros(3, 3), torch.zeros(3)))
    env.set_clips(torch.tensor([0, 1]))  # without it: the construction draw again
    torch.testing.assert_close(env.camera.jitter_pitch, drawn["jitter_pitch"])
