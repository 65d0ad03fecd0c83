# SPDX-License-Identifier: MIT
"""Per-env ring-buffer replay against a plain Python reference: overwrite order, masked (extra) records, windows."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.learn.world_model.replay import SequenceReplay
from dreamwarp.models.wm_batch import step_fields

N, C = 3, 5
SPEC = step_fields(prop_dim=2, action_dim=1, image_shape=(2, 4, 4), obj_state_dim=13, ig_dim=3)


def record(value: float, is_first: bool = False) -> dict[str, torch.Tensor]:
    """A record whose every float equals value + env index / 10 (so content identifies env and time)."""
    env = torch.arange(N).float() / 10
    v = value + env
    out = {}
    for k, fs in SPEC.items():
        if fs.kind == "bool":
            out[k] = torch.full((N,), is_first) if k == "is_first" else torch.zeros(N, dtype=torch.bool)
        elif fs.kind == "image":
            out[k] = (v / 100).view(N, 1, 1, 1).expand(N, *fs.shape).clone()
        elif k == "obj_contact":
            out[k] = torch.zeros(N)
        else:
            out[k] = v.view(N, *([1] * len(fs.shape))).expand(N, *fs.shape).clone()
    return out


def test_ring_buffer_keeps_the_last_capacity_steps_in_order():
    rep = SequenceReplay(N, C, SPEC)
    ref: list[list[float]] = [[] for _ in range(N)]
    for t in range(8):
        rep.add(record(float(t), is_first=t == 0))
        for e in range(N):
            ref[e] = (ref[e] + [t + e / 10])[-C:]
    assert rep.count.tolist() == [C] * N and rep.steps_added == 8
    # every window of length C must be the whole reference history of its env
    b = rep.sample(16, C)
    assert b["prop"].shape == (C, 16, 2) and b["image"].shape == (C, 16, 2, 4, 4) and b["image"].dtype == torch.uint8
    for j in range(16):
        vals = b["prop"][:, j, 0].tolist()
        e = round((vals[0] % 1) * 10)
        assert vals == pytest.approx(ref[e])
        # uint8 images store round(v / 100 * 255)
        assert b["image"][:, j, 0, 0, 0].tolist() == [round(v / 100 * 255) for v in ref[e]]


def test_masked_add_appends_only_for_masked_envs_and_keeps_others():
    rep = SequenceReplay(N, C, SPEC)
    for t in range(3):
        rep.add(record(float(t), is_first=t == 0))
    extra = record(100.0)
    rep.add(extra, mask=torch.tensor([False, True, False]))  # a kept terminal observation of env 1
    rep.add(record(3.0, is_first=True))
    assert rep.count.tolist() == [4, 5, 4]
    assert rep.steps_added == 4  # masked adds do not count as env steps
    got = {e: [] for e in range(N)}
    b = rep.sample(64, 4)
    for j in range(64):
        vals = b["prop"][:, j, 0].tolist()
        e = round((vals[-1] % 1) * 10)
        got[e].append(vals)
    assert all(v == pytest.approx([0.1, 1.1, 2.1, 100.1]) or v == pytest.approx([1.1, 2.1, 100.1, 3.1]) for v in got[1])
    assert all(v == pytest.approx([0.0, 1.0, 2.0, 3.0]) for v in got[0])


def test_windows_start_with_is_first_and_keep_inner_episode_starts():
    torch.manual_seed(0)
    rep = SequenceReplay(N, 40, SPEC, seed=1)
    for t in range(40):
        rep.add(record(float(t), is_first=t % 10 == 0))
    b = rep.sample(400, 12)
    assert bool(b["is_first"][0].all())
    starts = b["prop"][0, :, 0].floor()
    for j in range(400):
        t = (starts[j] + torch.arange(12)).long()
        assert torch.equal(b["is_first"][1:, j], (t[1:] % 10 == 0))
        assert torch.equal(b["prop"][:, j, 0].floor().long(), t)  # contiguous in time
    assert set(starts.long().tolist()) == set(range(0, 29))  # every start in the filled window is drawn


def test_not_ready_and_bad_input_are_errors():
    rep = SequenceReplay(N, C, SPEC)
    rep.add(record(0.0, True))
    assert not rep.ready(2)
    with pytest.raises(RuntimeError, match="needs 2 steps"):
        rep.sample(2, 2)
    with pytest.raises(ValueError, match="length 6 > capacity"):
        rep.sample(2, 6)
    bad = record(1.0)
    bad["prop"] = torch.zeros(N, 3)
    with pytest.raises(ValueError, match="'prop' has shape"):
        rep.add(bad)
    with pytest.raises(ValueError, match="mask"):
        rep.add(record(1.0), mask=torch.ones(N))


def test_from_sequences_and_state_dict_round_trip():
    T = 7
    data = {k: torch.stack([record(float(t), t == 0)[k] for t in range(T)]) for k in SPEC}
    rep = SequenceReplay.from_sequences(data, SPEC, image_dtype="float16", seed=3)
    assert rep.capacity == T and rep.ready(T)
    b = rep.sample(5, T)
    assert torch.equal(b["prop"], data["prop"][:, b["prop"][0, :, 0].mul(10).round().long() % 10])
    other = SequenceReplay(N, T, SPEC, image_dtype="float16")
    other.load_state_dict(rep.state_dict())
    assert all(torch.equal(rep.sample(4, 3)[k], other.sample(4, 3)[k]) for k in SPEC)
