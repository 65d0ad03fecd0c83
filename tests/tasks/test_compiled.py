# SPDX-License-Identifier: MIT
"""torch.compile of the task terms: same numbers as eager, no graph breaks, logged eager fallback."""

from __future__ import annotations

import logging

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.tasks.compiled import maybe_compile
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig


def test_maybe_compile_off_returns_the_function():
    def f(x):
        return x + 1

    assert maybe_compile(f, False) is f


def test_compile_failure_falls_back_to_eager_and_logs(caplog):
    def broken_backend(gm, example_inputs):  # noqa: ANN001, ANN202
        raise RuntimeError("no compiler on this machine")

    def f(x):
        return torch.sin(x) * 2

    g = maybe_compile(f, True, backend=broken_backend)
    x = torch.linspace(0, 1, 5)
    with caplog.at_level(logging.ERROR, logger="dreamwarp.tasks.compiled"):
        y = g(x)
    assert torch.equal(y, f(x))
    assert g.failed is not None and "no compiler" in g.failed
    assert any("running it eagerly" in r.getMessage() for r in caplog.records)
    assert torch.equal(g(x), f(x))  # stays eager


def test_real_errors_are_not_swallowed():
    def f(x):
        return x @ torch.ones(3, 3)

    g = maybe_compile(f, True, backend="eager")
    with pytest.raises(RuntimeError):
        g(torch.ones(2, 4))  # a shape error is the caller's bug, not a compiler failure


@pytest.mark.slow
def test_compiled_env_matches_eager_without_graph_breaks():
    """Every compiled term traces as one graph (fullgraph) and the env's numbers equal eager's."""
    import torch._dynamo

    torch._dynamo.reset()
    clips = load_clips(None).clips
    cfgs = [HoiEnvConfig(num_envs=2, object_name="box", seed=3, compile=c, compile_backend="aot_eager") for c in (False, True)]
    eager, comp = HoiEnv(cfgs[0], clips), HoiEnv(cfgs[1], clips)
    for name in ("_teacher_obs", "_proprio_obs", "_goal_obs", "_privileged_obs", "_reward", "_terminations", "_errors", "_hand_lost"):
        fn = getattr(comp, name)
        fn.compiled = torch.compile(fn.fn, backend="aot_eager", dynamic=False, fullgraph=True)  # a graph break raises
    o1, o2 = eager.reset(), comp.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(4):
        for k in o1:
            torch.testing.assert_close(o2[k], o1[k], rtol=1e-5, atol=1e-5)
        a = 0.2 * torch.randn(2, 153, generator=gen)
        o1, r1, t1, u1, i1 = eager.step(a)
        o2, r2, t2, u2, i2 = comp.step(a)
        torch.testing.assert_close(r2, r1, rtol=1e-5, atol=1e-6)
        assert torch.equal(t1, t2) and torch.equal(u1, u2)
        torch.testing.assert_close(i2["key_body_error"], i1["key_body_error"])
    for name in ("_teacher_obs", "_reward", "_terminations", "_errors"):
        assert getattr(comp, name).failed is None, name
