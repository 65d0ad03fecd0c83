# SPDX-License-Identifier: MIT
"""Performance-Conditioned Guidance (docs/student.md#pcg) against hand calculations: the EMAs, the
ratio update, the gating on both groups, role redraws, the annealing and fixed baselines, persistence."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.learn.algorithms.pcg import PCGConfig, PerformanceGuidance


def _pcg(roles: list[bool], cfg: PCGConfig | None = None) -> PerformanceGuidance:
    p = PerformanceGuidance(cfg or PCGConfig(), len(roles))
    p.teacher_driven = torch.tensor(roles)
    return p


def test_one_step_by_hand():
    p = _pcg([True, True, False, False])
    p.observe(torch.tensor([1.0, 0.5, 0.2, 0.4]))
    # mean_T = 0.75, mean_S = 0.3; R = 0.05 * mean (both start at 0)
    assert float(p.r_teacher) == pytest.approx(0.0375)
    assert float(p.r_student) == pytest.approx(0.015)
    # pi = 0.015 / 0.037501 = 0.399989; progress = pi / 0.85 = 0.470575; rho* = 0.8 - 0.470575 * 0.5 = 0.564712
    # rho = 0.95 * 0.8 + 0.05 * 0.564712 = 0.788236
    assert float(p.ratio) == pytest.approx(0.015 / 0.037501, rel=1e-6)
    assert float(p.rho) == pytest.approx(0.788236, abs=1e-6)


def test_several_steps_against_a_scalar_recomputation():
    roles = [[True, True, False, False], [True, True, False, False], [True, True, True, True], [True, False, False, False],
             [False, False, False, False], [False, True, True, False]]
    rewards = [[1.0, 0.5, 0.2, 0.4], [0.0, 0.0, 1.0, 1.0], [0.3, 0.3, 0.3, 0.3], [0.9, 0.1, 0.3, 0.2],
               [0.5, 0.5, 0.5, 0.5], [0.2, 0.6, 0.4, 0.1]]
    p = PerformanceGuidance(PCGConfig(), 4)
    rt = rs = 0.0
    rho = 0.8
    for m, r in zip(roles, rewards):
        p.teacher_driven = torch.tensor(m)
        p.observe(torch.tensor(r))
        t = [x for x, mm in zip(r, m) if mm]
        s = [x for x, mm in zip(r, m) if not mm]
        if t and s:  # only when both groups are non-empty
            rt = 0.95 * rt + 0.05 * sum(t) / len(t)
            rs = 0.95 * rs + 0.05 * sum(s) / len(s)
            progress = min(max(rs / (rt + 1e-6) / 0.85, 0.0), 1.0)
            rho = min(max(0.95 * rho + 0.05 * (0.8 - progress * 0.5), 0.3), 0.8)
        assert float(p.r_teacher) == pytest.approx(rt, abs=1e-7)
        assert float(p.r_student) == pytest.approx(rs, abs=1e-7)
        assert float(p.rho) == pytest.approx(rho, abs=1e-6)
    assert rho < 0.8 and 0 < rt and 0 < rs  # the sequence moved everything


def test_students_at_par_drive_rho_to_its_floor_never_below():
    p = _pcg([True, False] * 4)
    for _ in range(300):
        p.observe(torch.ones(8))  # pi ~ 1 > 0.85: progress 1, rho* = 0.3
    assert 0.3 <= float(p.rho) < 0.3 + 1e-5  # 0.3 + 0.5 * 0.95^300
    for _ in range(300):
        p.observe(torch.tensor([1.0, 0.0] * 4))  # students earn nothing: rho climbs back to rho_max
    assert 0.8 - 1e-4 < float(p.rho) <= 0.8


def test_redraw_only_touches_ended_envs_with_probability_rho():
    n = 20000
    p = PerformanceGuidance(PCGConfig(), n, seed=3)
    assert abs(float(p.teacher_driven.float().mean()) - 0.8) < 0.015  # drawn at construction with rho_0 = 0.8
    before = p.teacher_driven.clone()
    p.rho.fill_(0.3)
    done = torch.arange(n) % 2 == 0
    p.redraw(done)
    assert torch.equal(p.teacher_driven[~done], before[~done])
    assert abs(float(p.teacher_driven[done].float().mean()) - 0.3) < 0.015
    assert torch.equal(p.psi_eligible, ~p.teacher_driven)
    again = PerformanceGuidance(PCGConfig(), n, seed=3)
    assert torch.equal(again.teacher_driven, before)  # seeded


def test_anneal_and_fixed_baselines():
    c = PCGConfig(mode="anneal")
    # InterMimic's 1 - (it - 500) / 5000, capped at PCG's start rho_init 0.8 (both schedules start there)
    assert [c.anneal_rho(i) for i in (0, 500, 1500, 3000, 5000, 5500, 20000)] == pytest.approx(
        [0.8, 0.8, 0.8, 0.5, 0.3, 0.3, 0.3])
    assert c.anneal_rho(2000) == pytest.approx(0.7)
    p = _pcg([True, False], c)
    assert float(p.rho) == pytest.approx(PCGConfig().rho_init) == pytest.approx(0.8)
    p.set_iteration(3000)
    assert float(p.rho) == pytest.approx(0.5)
    p.observe(torch.tensor([1.0, 0.0]))
    assert float(p.rho) == pytest.approx(0.5) and float(p.r_teacher) == pytest.approx(0.05)  # EMAs logged, rho kept
    f = _pcg([True, False], PCGConfig(mode="fixed", rho_init=0.5))
    f.set_iteration(9000)
    f.observe(torch.tensor([1.0, 0.0]))
    assert float(f.rho) == 0.5


def test_state_dict_round_trip_continues_identically():
    a = PerformanceGuidance(PCGConfig(), 6, seed=1)
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        a.observe(torch.rand(6, generator=g))
        a.redraw(torch.rand(6, generator=g) < 0.5)
    b = PerformanceGuidance(PCGConfig(), 6, seed=99)
    b.load_state_dict(a.state_dict())
    for _ in range(5):
        r, d = torch.rand(6, generator=g), torch.rand(6, generator=g) < 0.5
        for x in (a, b):
            x.observe(r)
            x.redraw(d)
    assert torch.equal(a.teacher_driven, b.teacher_driven) and torch.equal(a.rho, b.rho)
    assert torch.equal(a.r_student, b.r_student)
    with pytest.raises(ValueError, match="envs"):
        PerformanceGuidance(PCGConfig(), 5).load_state_dict(a.state_dict())


def test_per_step_calls_do_not_sync(no_host_sync):
    p = PerformanceGuidance(PCGConfig(), 8)
    r, done = torch.rand(8), torch.rand(8) < 0.5
    with no_host_sync():
        p.observe(r)
        p.redraw(done)
        p.stats()


def test_bad_config_is_an_error():
    with pytest.raises(ValueError, match="mode"):
        PCGConfig(mode="nope")
    with pytest.raises(ValueError, match="rho_init"):
        PCGConfig(rho_init=0.9)
    with pytest.raises(ValueError, match="rho_min"):
        PCGConfig(rho_min=0.9)


def _teacher_share(student_reward, steps: int = 600, n: int = 2000) -> tuple[list[float], list[float]]:
    """Measured fraction of teacher-driven envs and rho after each step of a population whose episodes end with
    probability 0.05 per step; teachers earn 1 per step, students ``student_reward(t)``."""
    p = PerformanceGuidance(PCGConfig(), n, seed=0)
    g = torch.Generator().manual_seed(1)
    share, rho = [], []
    for t in range(steps):
        r = torch.where(p.teacher_driven, torch.ones(n), torch.full((n,), float(student_reward(t))))
        p.observe(r)
        p.redraw(torch.rand(n, generator=g) < 0.05)
        share.append(float(p.teacher_driven.float().mean()))
        rho.append(float(p.rho))
    return share, rho


def test_teacher_share_falls_as_the_students_catch_up_and_only_then():
    """The share of teacher-driven envs, counted, falls from rho_0 = 0.8 towards rho_min = 0.3 while the students'
    reward rises to the teachers' (pi > 0.85 from step ~170), step by step rather than at once, and follows rho with
    the episodes' turnover; students that earn nothing keep it at 0.8."""
    share, rho = _teacher_share(lambda t: min(1.0, t / 200))
    assert abs(share[0] - 0.8) < 0.03  # the first step's redraws ran at rho ~ 0.8
    windows = [sum(share[i:i + 100]) / 100 for i in range(0, 600, 100)]  # mean share of each 100 steps
    # measured: 0.75, 0.53, 0.31, then 0.29-0.30 at the floor (the counted share of 2000 envs)
    assert windows[0] > windows[1] + 0.1 > windows[2] + 0.2, windows  # falls window after window
    assert windows[0] > 0.7 and max(windows[3:]) < 0.33, windows  # from ~0.8 down to the floor 0.3, and stays
    assert abs(share[-1] - rho[-1]) < 0.04  # the counted share is rho's
    assert share[50] > 0.7  # not at once: after 50 steps (students at a quarter of the teachers' reward) still high
    flat, flat_rho = _teacher_share(lambda t: 0.0)
    assert min(flat) > 0.76 and max(flat) < 0.84 and min(flat_rho) > 0.8 - 1e-6, (min(flat), max(flat))
