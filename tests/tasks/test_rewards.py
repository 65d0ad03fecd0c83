# SPDX-License-Identifier: MIT
"""Teacher reward factors (docs/task.md#reward) against hand-computed values."""

import math

import pytest
import torch

from dreamwarp.rotations import quat_from_axis_angle
from dreamwarp.tasks.rewards import (
    RewardConfig,
    all_contact_reward,
    compute_reward,
    contact_energy,
    hand_contact_reward,
    human_energy,
    ig_energy_reference,
    interaction_graph_reward,
    object_energy,
    object_position_reward,
    object_rotation_reward,
    object_velocity_reward,
    other_contact_reward,
    position_reward,
    rotation_reward,
)
from dreamwarp.tasks.state_types import BodyState

CFG = RewardConfig()


def _pair(n: int = 1) -> tuple[BodyState, BodyState]:
    sim, ref = BodyState.zeros((n,)), BodyState.zeros((n,))
    for s in (sim, ref):
        s.body_pos[..., 2] = 1.0
        s.root_pos[..., 2] = 1.0
        s.ig[...] = torch.tensor([0.2, 0.0, 0.0])  # |ig| = 0.2 -> w_b = exp(-1)
    return sim, ref


def test_presets_and_source_values():
    assert (CFG.p, CFG.r, CFG.op, CFG.or_, CFG.opv, CFG.ig) == (30.0, 2.5, 5.0, 0.1, 0.1, 5.0)
    assert (CFG.cg_hand, CFG.cg_other, CFG.cg_all, CFG.eg1, CFG.eg2, CFG.eg3) == (5.0, 5.0, 3.0, 2e-5, 2e-5, 1e-9)
    new = RewardConfig.omomo_train_new()
    assert new.r == 1.5 and new.eg3 == 1e-11 and new.p == 30.0


def test_position_reward_weights_and_knee_ankle_quirk():
    w = math.exp(-1.0)
    for body, quirk_w, fixed_w in ((1, w, w), (2, 1.0, w), (3, 1.0, 1.0), (4, w, 1.0)):  # L_Hip, L_Knee, L_Ankle, L_Toe
        sim, ref = _pair()
        sim.body_pos[0, body, 0] += 0.1
        got = position_reward(sim, ref, CFG).item()
        assert got == pytest.approx(math.exp(-30 * 0.01 * quirk_w / 21), rel=1e-5), body
        fixed = position_reward(sim, ref, RewardConfig(ankle_weight_quirk=False)).item()
        assert fixed == pytest.approx(math.exp(-30 * 0.01 * fixed_w / 21), rel=1e-5), body
    assert CFG.ankle_weight_ids() == [2, 3, 6, 7]
    assert RewardConfig(ankle_weight_quirk=False).ankle_weight_ids() == [3, 4, 7, 8]


def test_rotation_reward_angle_times_one_minus_weight():
    sim, ref = _pair()
    sim.body_quat[0, 20] = quat_from_axis_angle(torch.tensor([0.0, 1.0, 0.0]), torch.tensor(0.3))
    expected = math.exp(-2.5 * 0.3 * (1 - math.exp(-1.0)) / 52)
    assert rotation_reward(sim, ref, CFG).item() == pytest.approx(expected, rel=1e-5)


def test_energy_terms_and_warmup():
    qd, prev = torch.ones(2, 153), torch.zeros(2, 153)
    e = human_energy(qd, prev, torch.tensor([2, 3]), CFG)
    assert e[0].item() == 1.0  # progress - start <= 2: forced to 1
    assert e[1].item() == pytest.approx(math.exp(-2e-5 * 900.0), rel=1e-6)
    lin, ang = torch.tensor([[0.1, 0.0, 0.0]]), torch.tensor([[0.0, 0.0, 0.3]])
    z = torch.zeros(1, 3)
    eo = object_energy(lin, z, ang, z, torch.tensor([5]), CFG).item()
    assert eo == pytest.approx(math.exp(-2e-5 * 9.0 / 3) * math.exp(-2e-5 * 81.0 / 3), rel=1e-6)


def test_object_position_is_local_xy_and_absolute_z():
    sim, ref = _pair()
    yaw = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0]), torch.tensor(math.pi / 2))
    sim.root_quat[0] = yaw
    ref.root_quat[0] = yaw
    ref.obj_pos[0] = torch.tensor([0.0, 0.1, 0.5])
    sim.obj_pos[0] = torch.tensor([0.0, 0.0, 0.5])
    assert object_position_reward(sim, ref, CFG).item() == pytest.approx(math.exp(-5 * 0.01 / 3), rel=1e-6)
    sim.root_pos[0, 2] = 0.4  # root height does not enter (z is absolute)
    assert object_position_reward(sim, ref, CFG).item() == pytest.approx(math.exp(-5 * 0.01 / 3), rel=1e-6)
    sim.root_pos[0, :2] = torch.tensor([0.0, -0.1])  # moving the root by the same offset cancels it
    assert object_position_reward(sim, ref, CFG).item() == pytest.approx(1.0, abs=1e-6)


def test_object_rotation_and_velocity():
    sim, ref = _pair()
    sim.obj_quat[0] = quat_from_axis_angle(torch.tensor([1.0, 0.0, 0.0]), torch.tensor(0.5))
    assert object_rotation_reward(sim, ref, CFG).item() == pytest.approx(math.exp(-0.1 * 0.5), rel=1e-5)
    sim.obj_lin_vel[0] = torch.tensor([0.3, 0.0, 0.0])
    assert object_velocity_reward(sim, ref, CFG).item() == pytest.approx(math.exp(-0.1 * 0.09 / 3), rel=1e-6)


def test_ig_energy_reference_single_pair_and_loop():
    k, p = torch.tensor([[[1.0, 0.0, 0.0]]]), torch.zeros(1, 1, 3)
    rk = torch.tensor([[[0.7, 0.0, 0.0]]])
    # one (k, n): both normalised weights are 1 -> e = 0.5 * |d|^2 * 2
    assert ig_energy_reference(k, p, rk, p).item() == pytest.approx(0.09, rel=1e-6)
    g = torch.Generator().manual_seed(1)
    key, pts, rkey, rpts = (torch.randn(2, m, 3, generator=g) for m in (3, 4, 3, 4))
    e = ig_energy_reference(key, pts, rkey, rpts)
    for i in range(2):
        ig = [[key[i, a] - pts[i, b] for b in range(4)] for a in range(3)]
        igr = [[rkey[i, a] - rpts[i, b] for b in range(4)] for a in range(3)]
        w1 = [[1 / max(float(ig[a][b].pow(2).sum()), 0.01) for b in range(4)] for a in range(3)]
        w2 = [[1 / max(float(igr[a][b].pow(2).sum()), 0.01) for b in range(4)] for a in range(3)]
        s1, s2 = sum(map(sum, w1)), sum(map(sum, w2))
        ref = 0.5 * sum(float((ig[a][b] - igr[a][b]).pow(2).sum()) * (w1[a][b] / s1 + w2[a][b] / s2) for a in range(3) for b in range(4))
        assert e[i].item() == pytest.approx(ref, rel=1e-5)
    assert interaction_graph_reward(torch.tensor([0.1]), CFG).item() == pytest.approx(math.exp(-0.5))


def test_hand_contact_reward():
    sim, ref = _pair()
    ref.contact[0, 17:33] = -1.0
    ref.contact[0, 20] = 1.0  # left hand must touch
    sim.contact[0, 17:21] = 1.0  # 4 of 16 left-hand bodies touch
    expected = 0.5 * (1 + math.exp(-5 * 12 / 16))  # right hand: no reference contact -> 1
    assert hand_contact_reward(sim, ref, CFG).item() == pytest.approx(expected, rel=1e-6)
    ref.contact[0, 40] = 1.0
    assert hand_contact_reward(sim, ref, CFG).item() == pytest.approx(expected * 0.5 * (1 + math.exp(-5.0)), rel=1e-6)


def test_other_contact_quirk_bodies_0_to_16():
    assert CFG.other_contact_ids() == list(range(17))
    fixed = RewardConfig(other_contact_quirk=False)
    assert fixed.other_contact_ids() == list(range(1, 17)) + [33, 34, 35]
    sim, ref = _pair()
    ref.contact[0, 16] = 1.0  # L_Elbow should touch, sim does not
    assert other_contact_reward(sim, ref, CFG).item() == pytest.approx(math.exp(-5 / 17), rel=1e-6)
    assert other_contact_reward(sim, ref, fixed).item() == pytest.approx(math.exp(-5 / 19), rel=1e-6)
    sim2, ref2 = _pair()
    ref2.contact[0, 34] = 1.0  # R_Shoulder: outside the quirky set
    assert other_contact_reward(sim2, ref2, CFG).item() == 1.0
    assert other_contact_reward(sim2, ref2, fixed).item() == pytest.approx(math.exp(-5 / 19), rel=1e-6)


def test_all_contact_penalises_touching_forbidden_bodies():
    sim, ref = _pair()
    ref.contact[0, [0, 13]] = -1.0
    sim.contact[0, 0] = 1.0  # pelvis touches although the reference forbids it; head does not
    assert all_contact_reward(sim, ref, CFG).item() == pytest.approx(math.exp(-3 / 52), rel=1e-6)


def test_contact_energy_forces_or_sum():
    f = torch.zeros(1, 52, 3)
    f[0, 3] = torch.tensor([30.0, -40.0, 30.0])
    assert contact_energy(f, CFG).item() == pytest.approx(math.exp(-1e-9 * 100.0**2), rel=1e-7)
    assert contact_energy(torch.tensor([100.0]), CFG).item() == contact_energy(f, CFG).item()


def test_compute_reward_is_the_product_and_one_when_tracking(make_state):
    sim = make_state(3, seed=5)
    ref = sim.clone()
    ref.contact = torch.where(torch.arange(52) < 17, -1.0, 0.0).expand(3, 52)  # no reference hand contact
    sim.contact = torch.zeros(3, 52)
    r, t = compute_reward(sim, ref, sim, torch.zeros(3), torch.zeros(3), torch.full((3,), 10), CFG)
    assert torch.allclose(r, torch.ones(3), atol=1e-5)
    sim2 = make_state(3, seed=6)
    sim2.contact = (sim2.contact > 0).float()
    r2, t2 = compute_reward(sim2, ref, sim, torch.rand(3), torch.rand(3) * 1e4, torch.full((3,), 10), CFG)
    prod = t2["b"] * t2["o"] * t2["ig"] * t2["cg"]
    assert torch.allclose(r2, prod) and torch.all(r2 < 1)
    assert torch.allclose(t2["b"], t2["p"] * t2["r"] * t2["pv"] * t2["rv"] * t2["energy_h"])
    assert set(t2) >= {"p", "r", "energy_h", "op", "or", "opv", "energy_o", "ig", "cg_hand", "cg_other", "cg_all", "energy_c"}
