# SPDX-License-Identifier: MIT
"""RSI start-frame / clip / slot sampling and the PSI buffer (docs/task.md#initialisation)."""

import pytest
import torch

from dreamwarp.tasks.reference_init import (
    INIT_STATE_DIM,
    PhysicalStateBuffer,
    ReferenceInitConfig,
    check_object_coverage,
    pack_init_state,
    sample_clips,
    sample_clips_balanced,
    sample_psi_slots,
    sample_start_frames,
    unpack_init_state,
)


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_init_state_layout_round_trip(make_state):
    s = make_state(4, seed=2)
    x = pack_init_state(s)
    assert x.shape == (4, 332) and INIT_STATE_DIM == 332
    u = unpack_init_state(x)
    assert torch.equal(u["joint_qd"], s.joint_qd) and torch.equal(u["root_ang_vel"], s.body_ang_vel[:, 0])
    assert torch.equal(u["obj_quat"], s.obj_quat)
    with pytest.raises(ValueError, match="expected 332"):
        unpack_init_state(torch.zeros(2, 331))


def test_clip_sampling_respects_object_and_balances():
    clip_object = torch.tensor([0, 0, 1, 1, 1, 2])
    env_object = torch.tensor([0, 1, 2] * 3000)
    c = sample_clips(env_object, clip_object, _gen())
    assert torch.equal(clip_object[c], env_object)
    counts = torch.bincount(c[env_object == 1], minlength=6)[2:5].float()
    assert torch.allclose(counts / counts.sum(), torch.full((3,), 1 / 3), atol=0.03)
    visits = torch.tensor([0, 0, 9, 0, 0, 0])  # clip 2 visited often -> weight 1/10 vs 1
    b = sample_clips_balanced(torch.ones(6000, dtype=torch.long), clip_object, visits, _gen(1))
    frac = (b == 2).float().mean().item()
    assert frac == pytest.approx(0.1 / 2.1, abs=0.015)
    with pytest.raises(ValueError, match=r"object ids \[3\]"):
        check_object_coverage(torch.tensor([0, 3]), clip_object)


def test_start_and_random_modes():
    lengths = torch.tensor([250, 320])
    rr = torch.zeros(2, 3, 320)
    rr[:, 0] = 1.0
    ids = torch.tensor([0, 1] * 2000)
    assert torch.all(sample_start_frames(ids, lengths, rr, ReferenceInitConfig(mode="start"), _gen()) == 0)
    f = sample_start_frames(ids, lengths, rr, ReferenceInitConfig(mode="random"), _gen())
    assert torch.all(f[ids == 0] == 0)  # L - 300 < 1 -> window {0}
    f1 = f[ids == 1]
    assert f1.min() >= 0 and f1.max() <= 19 and len(torch.unique(f1)) == 20  # [0, 20)


def test_hybrid_prefers_low_scored_frames():
    lengths = torch.tensor([304])  # window [0, 4)
    rr = torch.zeros(1, 3, 304)
    rr[:, 0] = 1.0
    rr[0, 1, 1] = 1.0  # frame 1: sum 2 -> half the weight; frame 2: sum 4 -> a quarter
    rr[0, 1, 2], rr[0, 2, 2] = 2.0, 1.0
    n = 20000
    f = sample_start_frames(torch.zeros(n, dtype=torch.long), lengths, rr, ReferenceInitConfig(), _gen(3))
    freq = torch.bincount(f, minlength=4)[:4].float() / n
    w = torch.tensor([1.0, 0.5, 0.25, 1.0])
    p = 0.9 * w / w.sum()
    p[0] += 0.1  # hybridInitProb 0.1 -> frame 0
    assert torch.allclose(freq, p, atol=0.012) and f.max() < 4


def test_slot_sampling_proportional_to_score():
    rr = torch.zeros(1, 3, 5)
    rr[0, :, 2] = torch.tensor([1.0, 0.6, 0.4])
    s = sample_psi_slots(rr, torch.zeros(20000, dtype=torch.long), torch.full((20000,), 2), _gen(4))
    freq = torch.bincount(s, minlength=3).float() / 20000
    assert torch.allclose(freq, torch.tensor([0.5, 0.3, 0.2]), atol=0.015)


def _loop_update(ref_reward, states, history, lengths, done, clip_ids, start, progress, cfg):
    """Straightforward port of the D.6 rule, env by env and frame by frame."""
    rr, st = ref_reward.clone(), states.clone()
    r, psi = cfg.rollout_length, cfg.psi
    m, t_max = rr.shape[0], rr.shape[2]
    best = torch.full((m, t_max), -1.0)
    best_env = torch.full((m, t_max), -1, dtype=torch.long)
    any_active = False
    for i in range(done.shape[0]):
        c, L = int(clip_ids[i]), int(lengths[clip_ids[i]])
        if not done[i] or L <= r:
            continue
        any_active = True
        s, e = int(start[i]), int(progress[i])
        if e <= s + cfg.psi_min_run:
            continue
        end_i = min(L, s + r)
        for t in range(s + cfg.psi_margin, e - cfg.psi_margin):
            sc = (e - t) / (end_i - t)
            if sc > best[c, t]:
                best[c, t], best_env[c, t] = sc, i
    for c in range(m):
        L = int(lengths[c])
        if L <= r:
            continue
        for t in range(t_max):
            if L - t < r:
                break
            i = int(best_env[c, t])
            if i < 0:
                continue
            idx = t - int(start[i])
            if 0 < idx < r and best[c, t] > cfg.psi_score_threshold:
                slot = 1 + int(rr[c, 1:, t].argmin())
                rr[c, slot, t] = best[c, t]
                st[c, slot, t] = history[i, idx]
    if any_active:
        rr[:, 1:] *= 1 - cfg.psi_decay
    return rr, st


def test_psi_update_by_hand():
    cfg = ReferenceInitConfig(psi=3)
    lengths = torch.tensor([400, 200])
    mocap = torch.randn(2, 400, 332, generator=_gen(5))
    buf = PhysicalStateBuffer(lengths, mocap, num_envs=3, cfg=cfg)
    assert buf.ref_reward[:, 0].eq(1).all() and buf.ref_reward[:, 1:].eq(0).all()
    assert torch.equal(buf.states[:, 2], mocap)
    hist = torch.randn(3, 300, 332, generator=_gen(6))
    for k in range(300):  # record the same states the loop reference reads
        buf.record(hist[:, k], torch.tensor([50 + k, 50 + k, k]), torch.tensor([50, 50, 0]))
    assert torch.equal(buf.history, hist)
    done = torch.tensor([True, True, True])
    clip_ids, start, progress = torch.tensor([0, 0, 1]), torch.tensor([50, 50, 0]), torch.tensor([330, 200, 150])
    buf.update(done, clip_ids, start, progress)
    # env 0 wins at t = 60: (330 - 60) / (350 - 60); accepted for t in [60, 100] (t <= L - 300)
    d = 1 - 1e-5
    assert buf.ref_reward[0, 1, 60].item() == pytest.approx(270 / 290 * d, rel=1e-6)
    assert torch.equal(buf.states[0, 1, 60], hist[0, 10])
    assert buf.ref_reward[0, 1, 101].item() == 0.0 and buf.ref_reward[0, 1, 59].item() == 0.0
    assert buf.ref_reward[1, 1:].eq(0).all() and torch.equal(buf.states[1], mocap[1][None].expand(3, -1, -1))
    # a second, better run fills the other (still empty, lowest-scoring) slot; slot 1 keeps its state
    first = buf.ref_reward[0, 1, 60].item()
    buf.update(done, clip_ids, start, torch.tensor([345, 200, 150]))
    assert buf.ref_reward[0, 2, 60].item() == pytest.approx(285 / 290 * d, rel=1e-6)
    assert buf.ref_reward[0, 1, 60].item() == pytest.approx(first * d, rel=1e-6)
    assert torch.equal(buf.states[0, 2, 60], hist[0, 10])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_psi_update_matches_loop_reference(seed):
    g = _gen(seed)
    cfg = ReferenceInitConfig(psi=3, rollout_length=40, psi_min_run=5, psi_margin=2)
    lengths = torch.tensor([90, 35, 60])
    t_max, n = 90, 8
    buf = PhysicalStateBuffer(lengths, torch.randn(3, t_max, 332, generator=g), num_envs=n, cfg=cfg)
    for rnd in range(4):
        clip_ids = torch.randint(0, 3, (n,), generator=g)
        start = torch.minimum(torch.randint(0, 50, (n,), generator=g), (lengths[clip_ids] - 40).clamp_min(0))
        run = torch.randint(0, 40, (n,), generator=g)
        progress = torch.minimum(start + run, torch.minimum(lengths[clip_ids], start + 40) - 1)
        done = torch.rand(n, generator=g) < 0.7
        buf.history = torch.randn(n, 40, 332, generator=g)
        expected = _loop_update(buf.ref_reward, buf.states, buf.history, lengths, done, clip_ids, start, progress, cfg)
        buf.update(done, clip_ids, start, progress)
        assert torch.allclose(buf.ref_reward, expected[0]), rnd
        assert torch.equal(buf.states, expected[1]), rnd
    assert (buf.ref_reward[:, 1:] > 0).any()  # the scenario did exercise overwrites


def test_psi_eligible_mask_and_student_only():
    cfg = ReferenceInitConfig(psi=2, rollout_length=40, psi_min_run=5, psi_margin=2, student_only=True)
    buf = PhysicalStateBuffer(torch.tensor([90]), torch.zeros(1, 90, 332), num_envs=2, cfg=cfg)
    args = (torch.tensor([True, True]), torch.tensor([0, 0]), torch.tensor([10, 10]), torch.tensor([49, 49]))
    with pytest.raises(ValueError, match="eligible"):
        buf.update(*args)
    before = buf.ref_reward.clone()
    buf.update(*args, eligible=torch.tensor([False, False]))
    assert torch.equal(buf.ref_reward, before)  # no update, no decay
    buf.update(*args, eligible=torch.tensor([False, True]))
    assert (buf.ref_reward[0, 1] > 0.5).any()


def test_sample_uses_the_buffer():
    cfg = ReferenceInitConfig(mode="start", psi=2)
    mocap = torch.arange(2 * 10 * 332, dtype=torch.float32).view(2, 10, 332)
    buf = PhysicalStateBuffer(torch.tensor([10, 10]), mocap, num_envs=1, cfg=cfg)
    frames, slots, init = buf.sample(torch.tensor([1, 0]), _gen())
    assert frames.tolist() == [0, 0] and slots.tolist() == [0, 0]
    assert torch.equal(init, mocap[[1, 0], 0])


def test_single_slot_buffer_records_and_updates_nothing():
    buf = PhysicalStateBuffer(torch.tensor([400]), torch.zeros(1, 400, 332), num_envs=2, cfg=ReferenceInitConfig(psi=1))
    assert buf.history is None
    buf.record(torch.ones(2, 332), torch.tensor([5, 6]), torch.tensor([0, 0]))
    buf.update(torch.tensor([True, True]), torch.tensor([0, 0]), torch.tensor([0, 0]), torch.tensor([299, 299]))
    assert buf.ref_reward.shape == (1, 1, 400) and torch.all(buf.ref_reward == 1)
