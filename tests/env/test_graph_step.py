# SPDX-License-Identifier: MIT
"""HoiEnvConfig.graph_step on the CPU: the static-buffer step (static inputs, carried state, static outputs; what a
CUDA graph replays, dreamwarp.env.graph_step) gives the plain step's observations, final observations, rewards and
terminations over steps with resets, keeps its state and outputs at fixed addresses, and makes no host sync."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

sys.path.insert(0, str(Path(__file__).parent))
from host_sync_steps import steps_without_host_sync

N = 4


def _env(graph_step: bool, camera: bool = False) -> HoiEnv:
    # a low key-body threshold makes envs fail (and reset) within a few steps
    cfg = HoiEnvConfig(num_envs=N, object_name="box", camera=camera, seed=3, graph_step=graph_step,
                       terminations=TerminationConfig(key_body_error=0.05))
    return HoiEnv(cfg, load_clips(None).clips)


def _ptrs(env: HoiEnv) -> dict[str, int]:
    """Addresses of the state a replayed graph reads and writes."""
    out = {k: getattr(env, k).data_ptr() for k in ("clip", "progress", "start", "episode_return", "episode_length")}
    out["hand_counter"] = env.hand_counter.counts.data_ptr()
    out.update({f"prev.{k}": getattr(env.prev, k).data_ptr() for k in env.prev.__dataclass_fields__})
    return out


def _leaves(tree, prefix=""):
    if isinstance(tree, torch.Tensor):
        yield prefix, tree
    elif isinstance(tree, dict):
        for k, v in tree.items():
            yield from _leaves(v, f"{prefix}/{k}")
    elif isinstance(tree, (tuple, list)):
        for i, v in enumerate(tree):
            yield from _leaves(v, f"{prefix}/{i}")


def _assert_same_step(a, b, step):
    (o_a, r_a, te_a, tr_a, i_a), (o_p, r_p, te_p, tr_p, i_p) = a, b
    assert list(o_a) == list(o_p) and list(i_a["final_obs"]) == list(i_p["final_obs"]), step
    for k in o_p:
        torch.testing.assert_close(o_a[k], o_p[k], rtol=1e-5, atol=1e-5, msg=f"obs[{k}] step {step}")
        torch.testing.assert_close(i_a["final_obs"][k], i_p["final_obs"][k], rtol=1e-5, atol=1e-5, msg=f"final[{k}] {step}")
    torch.testing.assert_close(r_a, r_p, rtol=1e-5, atol=1e-6, msg=f"reward step {step}")
    assert torch.equal(te_a, te_p) and torch.equal(tr_a, tr_p), step
    for k in ("clip", "progress", "episode_length"):
        assert torch.equal(i_a[k], i_p[k]), (k, step)
    for k in i_p["reward_terms"]:
        torch.testing.assert_close(i_a["reward_terms"][k], i_p["reward_terms"][k], rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_static_step_equals_the_plain_step_over_resets():
    static, plain = _env(True), _env(False)
    assert static.graph_step is not None and plain.graph_step is None
    static.reset(), plain.reset()
    g = torch.Generator().manual_seed(0)
    ended = torch.zeros(N, dtype=torch.long)
    ptrs = outs = kept = None
    for step in range(20):
        if step == 12:  # state rebound between steps (reset): copied into the static state before the next step
            static.reset(), plain.reset()
        a = 0.3 * torch.randn(N, 153, generator=g)
        out_s = static.step(a)
        out_p = plain.step(a)
        _assert_same_step(out_s, out_p, step)
        ended += (out_p[2] | out_p[3]).long()
        if kept is not None:  # what the caller kept of the last step is its own: not overwritten by this step
            torch.testing.assert_close(kept[0]["teacher"], kept[1], rtol=0, atol=0)
            assert not torch.equal(kept[0]["teacher"], out_s[0]["teacher"])
        kept = (out_s[0], out_s[0]["teacher"].clone())
        leaves = {k: v.data_ptr() for k, v in _leaves(static.graph_step.out)}
        if ptrs is None:
            ptrs, outs = _ptrs(static), leaves
        assert _ptrs(static) == ptrs, step  # the carried state stays where the graph reads it
        assert leaves == outs, step  # the static outputs (what the graph writes) too
        assert not set(v.data_ptr() for _, v in _leaves(out_s)) & set(outs.values())  # the caller gets copies
        assert static._obs is out_s[0]
    assert ended.sum() >= 3  # resets happened inside the compared steps
    for k in ("root_pos", "joint_q", "obj_pos"):  # the envs stayed in lockstep
        torch.testing.assert_close(getattr(static.sim.state, k), getattr(plain.sim.state, k))
    torch.testing.assert_close(static.psi.ref_reward, plain.psi.ref_reward)
    # the comparison can fail: another action sequence gives other observations
    other = _env(True)
    other.reset()
    o = other.step(0.3 * torch.randn(N, 153, generator=torch.Generator().manual_seed(1)))[0]
    plain.set_clips(torch.zeros(N, dtype=torch.long))
    assert not torch.allclose(o["teacher"], out_p[0]["teacher"])


@pytest.mark.slow
def test_static_step_follows_set_clips_and_load_state_dict():
    static, plain = _env(True), _env(False)
    static.reset(), plain.reset()
    g = torch.Generator().manual_seed(2)
    for _ in range(3):
        a = 0.3 * torch.randn(N, 153, generator=g)
        static.step(a), plain.step(a)
    saved = plain.state_dict()
    kept = saved["clip"].clone()
    static.load_state_dict(saved), plain.load_state_dict(saved)
    for step in range(4):
        a = 0.3 * torch.randn(N, 153, generator=g)
        _assert_same_step(static.step(a), plain.step(a), step)
    assert torch.equal(saved["clip"], kept)  # the static path copied the loaded state, it did not write into it
    clips = torch.tensor([0, 1, 0, 1]) % static.motion.num_clips
    static.set_clips(clips), plain.set_clips(clips)
    for step in range(4):
        a = 0.3 * torch.randn(N, 153, generator=g)
        _assert_same_step(static.step(a), plain.step(a), 10 + step)


def test_static_step_with_resets_makes_no_host_sync(no_host_sync):
    obs, _, dones = steps_without_host_sync(_env(True, camera=True), no_host_sync)  # its first step binds the buffers
    assert dones > 0
    assert set(obs) == {"teacher", "proprio", "goal", "privileged", "image"}


@pytest.mark.slow
def test_failed_capture_falls_back_to_the_eager_static_step(monkeypatch, caplog):
    """A capture that fails leaves Python attributes bound to tensors it never computed (a capture executes nothing):
    the step rebinds the static state, logs the error once and runs eagerly, with the plain step's numbers."""
    static, plain = _env(True), _env(False)
    gs = static.graph_step
    gs.cuda, gs.warmup = True, 1  # take the CUDA branches: one warm-up step, then the capture
    monkeypatch.setattr(torch.cuda, "synchronize", lambda *a, **k: None)
    monkeypatch.setattr(torch.cuda, "current_stream", lambda *a, **k: _NoStream())
    monkeypatch.setattr(torch.cuda, "stream", lambda s: _NoStream())
    gs._stream = _NoStream()

    def failing_capture():
        static.clip = torch.full_like(static.clip, -1)  # what a half-recorded step leaves behind
        static.prev = static.prev.map(torch.empty_like)
        raise RuntimeError("operation not permitted when stream is capturing")

    gs._capture = failing_capture
    static.reset(), plain.reset()
    g = torch.Generator().manual_seed(4)
    for step in range(5):
        a = 0.3 * torch.randn(N, 153, generator=g)
        _assert_same_step(static.step(a), plain.step(a), step)
    assert gs.failed is not None and "not permitted" in gs.failed and gs.graph is None
    assert sum("capturing the control step failed" in r.message for r in caplog.records) == 1


class _NoStream:
    """Stands in for a CUDA stream on the CPU (the warm-up step's stream fences)."""

    def wait_stream(self, other) -> None:  # noqa: ANN001
        pass

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc) -> None:  # noqa: ANN002
        return None
