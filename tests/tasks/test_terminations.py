# SPDX-License-Identifier: MIT
"""Terminations (docs/task.md#terminations): each failure with its gate, timeouts kept separate, hand-contact counters."""

import pytest
import torch

from dreamwarp.tasks.terminations import (
    HandContactCounter,
    TerminationConfig,
    compute_terminations,
    hand_contact_lost,
    ig_ratios_reference,
    timeouts,
)


def _inputs(n: int = 1, **over):
    base = dict(
        root_height=torch.full((n,), 0.9),
        progress=torch.full((n,), 50),
        start=torch.zeros(n, dtype=torch.long),
        clip_length=torch.full((n,), 200),
        key_body_error=torch.zeros(n),
        object_error=torch.zeros(n),
        ig_ratio_ref=torch.zeros(n),
        ig_ratio_sim=torch.zeros(n),
        hand_contact_exceeded=torch.zeros(n, dtype=torch.bool),
    )
    base.update(over)
    return base


def test_nothing_fires_on_a_healthy_state():
    t = compute_terminations(**_inputs())
    assert not t.terminated.any() and not t.truncated.any() and not t.done.any()


@pytest.mark.parametrize(
    "field,value,reason",
    [
        ("root_height", 0.29, "fall"),
        ("key_body_error", 0.51, "key_body"),
        ("object_error", 0.51, "object"),
        ("ig_ratio_ref", 2.01, "ig"),
        ("ig_ratio_sim", 2.01, "ig"),
    ],
)
def test_each_failure_and_its_threshold(field, value, reason):
    t = compute_terminations(**_inputs(**{field: torch.tensor([value])}))
    assert t.terminated.item() and t.reasons[reason].item() and not t.truncated.item()
    at_threshold = {"root_height": 0.3, "key_body_error": 0.5, "object_error": 0.5, "ig_ratio_ref": 2.0, "ig_ratio_sim": 2.0}
    assert not compute_terminations(**_inputs(**{field: torch.tensor([at_threshold[field]])})).terminated.item()


def test_gates_progress_gt_start_plus_one_and_absolute_fall_gate():
    bad = dict(key_body_error=torch.tensor([1.0, 1.0, 1.0]), hand_contact_exceeded=torch.tensor([True, True, True]))
    t = compute_terminations(**_inputs(3, progress=torch.tensor([10, 11, 12]), start=torch.tensor([10, 10, 10]), **bad))
    assert t.reasons["key_body"].tolist() == [False, False, True]
    assert t.reasons["hand_contact"].tolist() == [False, False, True]
    # fall: progress > 1 in absolute terms (quirk), independent of the start frame by default
    low = torch.tensor([0.1, 0.1, 0.1])
    f = compute_terminations(**_inputs(3, root_height=low, progress=torch.tensor([1, 2, 11]), start=torch.tensor([0, 0, 10])))
    assert f.reasons["fall"].tolist() == [False, True, True]
    g = compute_terminations(
        **_inputs(3, root_height=low, progress=torch.tensor([1, 2, 11]), start=torch.tensor([0, 0, 10])),
        cfg=TerminationConfig(fall_gate_from_start=True),
    )
    assert g.reasons["fall"].tolist() == [False, True, False]


def test_timeouts_are_truncations_not_failures():
    assert timeouts(torch.tensor([199, 198]), torch.tensor([0, 0]), torch.tensor([200, 200]))["clip_end"].tolist() == [True, False]
    r = timeouts(torch.tensor([299, 298, 309]), torch.tensor([0, 0, 10]), torch.tensor([500, 500, 500]))["rollout_end"]
    assert r.tolist() == [True, False, True]
    t = compute_terminations(**_inputs(2, progress=torch.tensor([199, 199]), object_error=torch.tensor([0.0, 0.9])))
    assert t.truncated.tolist() == [True, False]  # a failure on the last step counts as terminated
    assert t.terminated.tolist() == [False, True] and t.reasons["clip_end"].tolist() == [True, True]


def test_nonfinite_obs_and_disabled_early_termination():
    obs = torch.tensor([[0.0, 1.0], [float("nan"), 0.0]])
    t = compute_terminations(**_inputs(2), obs=obs)
    assert t.reasons["nonfinite"].tolist() == [False, True] and t.terminated.tolist() == [False, True]
    off = compute_terminations(**_inputs(root_height=torch.tensor([0.0])), cfg=TerminationConfig(early_termination=False))
    assert not off.terminated.any()


def test_hand_contact_lost_and_counter():
    sim, ref = torch.zeros(3, 52), torch.zeros(3, 52)
    ref[0, 20] = 1.0  # left hand should touch; sim does not
    ref[1, 40] = 1.0
    sim[1, 36] = 1.0  # right hand should touch and does (another right-hand body)
    ref[2, 5] = 1.0  # not a hand body
    assert hand_contact_lost(sim, ref).tolist() == [[True, False], [False, False], [False, False]]

    c = HandContactCounter(2)
    lost = torch.tensor([[True, False], [True, True]])
    for _ in range(10):
        c.update(lost)
    assert not c.exceeded(10).any()
    c.update(lost)
    assert c.exceeded(10).tolist() == [True, True] and c.counts.tolist() == [[11, 0], [11, 11]]
    c.update(torch.tensor([[False, False], [True, False]]))  # contact regained -> zero
    assert c.counts.tolist() == [[0, 0], [12, 0]]
    c.reset(torch.tensor([False, True]))
    assert c.counts.tolist() == [[0, 0], [0, 0]]
    c.update(lost)
    c.reset(torch.tensor([0]))
    assert c.counts.tolist() == [[0, 0], [1, 1]]
    with pytest.raises(ValueError, match="expected"):
        c.update(torch.zeros(3, 2, dtype=torch.bool))


def test_ig_ratios_by_hand():
    k, p = torch.tensor([[[1.0, 0.0, 0.0]]]), torch.zeros(1, 1, 3)
    rk = torch.tensor([[[0.2, 0.0, 0.0]]])
    r_ref, r_sim = ig_ratios_reference(k, p, rk, p)
    assert r_ref.item() == pytest.approx(0.8 / 0.5) and r_sim.item() == pytest.approx(0.8 / 1.0)
    k2 = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]]])
    rk2 = torch.tensor([[[0.2, 0.0, 0.0], [0.0, 0.1, 0.0]]])  # second body: d = 2.9
    r_ref, r_sim = ig_ratios_reference(k2, p, rk2, p)
    assert r_ref.item() == pytest.approx(2.9 / 0.5) and r_sim.item() == pytest.approx(2.9 / 3.0)
