# SPDX-License-Identifier: MIT
"""Building blocks of the synthetic clips: curves, two-link IK, paths and footsteps."""

from __future__ import annotations

import math

import torch

from dreamwarp.data.synth_body import arm_chain, hand_frame, leg_chain
from dreamwarp.data.synth_motion import (
    DTYPE,
    keyframes,
    lower_envelope,
    min_jerk,
    path_from_segments,
    plan_footsteps,
    smooth,
)
from dreamwarp.rotations import quat_apply, quat_from_axis_angle


def test_curves():
    tau = torch.linspace(0, 1, 11, dtype=DTYPE)
    s = min_jerk(tau)
    assert s[0] == 0 and s[-1] == 1 and (torch.diff(s) > 0).all()
    k = keyframes(30, [(5, 1.0), (15, 3.0), (25, 2.0)])
    assert k[:6].eq(1.0).all() and k[15] == 3.0 and k[25:].eq(2.0).all()
    v = keyframes(10, [(2, [0.0, 1.0]), (8, [4.0, -1.0])])
    assert v.shape == (10, 2) and torch.equal(v[8], torch.tensor([4.0, -1.0], dtype=DTYPE))
    x = torch.arange(20, dtype=DTYPE) ** 2
    assert torch.allclose(smooth(x, 2)[5], x[3:8].mean())
    g = torch.Generator().manual_seed(0)
    bound = torch.rand(200, generator=g, dtype=DTYPE)
    env = lower_envelope(bound, 3)
    assert (env <= bound + 1e-12).all() and torch.diff(env).abs().max() < torch.diff(bound).abs().max()


def test_two_link_ik_is_exact_and_bends_toward_the_pole():
    g = torch.Generator().manual_seed(1)
    for chain in (leg_chain(0), leg_chain(1), arm_chain(0), arm_chain(1)):
        n = 64
        direction = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=DTYPE), dim=-1)
        dist = chain.max_reach * (0.4 + 0.55 * torch.rand(n, generator=g, dtype=DTYPE))
        base = torch.randn(n, 3, generator=g, dtype=DTYPE)
        target = base + direction * dist[:, None]
        pole = torch.randn(n, 3, generator=g, dtype=DTYPE)
        q1, theta, ratio = chain.solve(base, target, pole)
        o1, o2 = torch.tensor(chain.o1, dtype=DTYPE), torch.tensor(chain.o2, dtype=DTYPE)
        axis = torch.tensor(chain.axis, dtype=DTYPE).expand(n, 3)
        joint2 = base + quat_apply(q1, o1.expand(n, 3))
        end = joint2 + quat_apply(q1, quat_apply(quat_from_axis_angle(axis, theta), o2.expand(n, 3)))
        assert (end - target).norm(dim=-1).max() < 1e-9
        assert torch.allclose(ratio, dist / chain.max_reach)
        # joint 2 lies on the pole's side of the base-end line
        line = direction
        off = joint2 - base
        off = off - (off * line).sum(-1, keepdim=True) * line
        pole_perp = pole - (pole * line).sum(-1, keepdim=True) * line
        assert ((off * pole_perp).sum(-1) > 0).all()
    # beyond reach: clamped, falling short along the same line
    q1, theta, ratio = leg_chain(0).solve(torch.zeros(1, 3, dtype=DTYPE), torch.tensor([[0.0, 0.0, -2.0]], dtype=DTYPE),
                                          torch.tensor([[1.0, 0.0, 0.0]], dtype=DTYPE))
    assert ratio[0] > 2.0 and torch.isfinite(q1).all()


def test_hand_frame_supports_the_hand():
    for i in (0, 1):
        hf = hand_frame(i)
        assert abs(float(hf.normal @ hf.finger)) < 1e-12
        assert float(hf.normal[2]) < -0.8  # the palm side is -z of the wrist frame (T-pose palms down)
        assert float(hf.finger[1]) * (1 if i == 0 else -1) > 0.8  # fingers along +y (left) / -y (right)


def test_path_and_footsteps():
    fps = 30.0
    xy, heading, walks = path_from_segments((0.0, 0.0), 0.0, [("stand", 0.5), ("walk", 2.0, 1.2, math.pi / 4, 1), ("stand", 0.5)], fps)
    assert xy.shape == (91, 2) and walks == [(15, 75)]
    assert torch.allclose(torch.diff(xy, dim=0).norm(dim=-1).sum(), torch.tensor(1.2, dtype=DTYPE), atol=1e-9)
    assert math.isclose(float(heading[-1]), math.pi / 4)
    back, _, _ = path_from_segments((0.0, 0.0), 0.0, [("walk", 1.0, 0.5, 0.0, -1)], fps)
    assert torch.allclose(back[-1], torch.tensor([-0.5, 0.0], dtype=DTYPE))
    steps = plan_footsteps(xy, heading, walks, half_width=0.1, ankle_height=(0.05, 0.06), fps=fps, max_step=0.4)
    for i, h in enumerate((0.05, 0.06)):
        st = steps.stance[:, i]
        assert torch.allclose(steps.ankle_pos[st, i, 2], torch.tensor(h, dtype=DTYPE))  # planted on the floor
        moving = torch.diff(steps.ankle_pos[:, i], dim=0).norm(dim=-1) > 1e-9
        assert not (moving & st[1:] & st[:-1]).any()  # a stance foot does not slide
        assert (steps.ankle_pos[~st, i, 2] >= h).all()
    assert steps.stance.any(1).all()  # never both feet in the air
    swings = [int((torch.diff(steps.stance[:, i].int()) == -1).sum()) for i in range(2)]
    assert abs(swings[0] - swings[1]) <= 1 and sum(swings) >= 4  # alternating steps
    end = xy[-1] + 0.1 * torch.tensor([-math.sin(math.pi / 4), math.cos(math.pi / 4)], dtype=DTYPE)
    assert torch.allclose(steps.ankle_pos[-1, 0, :2], end, atol=1e-9)  # feet side by side at the end pose
