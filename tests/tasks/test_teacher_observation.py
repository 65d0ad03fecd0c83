# SPDX-License-Identifier: MIT
"""Teacher observation (docs/task.md#teacher-observation): layout, heading invariance, hand-computed items, quirk flags."""

import math

import pytest
import torch

from dreamwarp.rotations import quat_from_axis_angle, quat_mul
from dreamwarp.tasks.state_types import BodyState
from dreamwarp.tasks.teacher_observation import (
    TeacherObsConfig,
    contact_difference,
    ig_transform,
    nearest_point_vectors,
    reference_frame_indices,
    teacher_obs_dim,
    teacher_obs_layout,
    teacher_obs_slices,
    teacher_observation,
    teacher_observation_iter,
)

Z = torch.tensor([0.0, 0.0, 1.0])


def _yaw(a: float, n: int = 1) -> torch.Tensor:
    return quat_from_axis_angle(Z.expand(n, 3), torch.full((n,), a))


def test_layout_matches_the_dims_table():
    dims = dict(teacher_obs_layout())
    assert sum(dims.values()) == 1599 and teacher_obs_dim() == 3198
    assert dims["local_body_pos"] == 153 and dims["local_body_rot"] == 312 and dims["contact"] == 31
    assert dims["diff_no_hand_body_rot"] == 132 and dims["diff_no_hand_body_ang_vel"] == 66 and dims["ig"] == 156
    items_1_13 = sum(d for name, d in teacher_obs_layout()[:13])
    assert items_1_13 == 1359  # D.2: items 1-13 sum to 1359, 14-16 to 21
    assert sum(d for _, d in teacher_obs_layout()[13:19]) == 21


def test_full_observation_shape_and_bad_reference(make_state):
    sim, ref = make_state(3, seed=0), make_state(3, seed=1, batch=(2,))
    obs = teacher_observation(sim, ref)
    assert obs.shape == (3, 3198) and torch.isfinite(obs).all()
    assert torch.allclose(obs[:, 1599:], teacher_observation_iter(sim, ref.at(1)))
    with pytest.raises(ValueError, match=r"must be \[N, 2\]"):
        teacher_observation(sim, make_state(3, seed=1, batch=(3,)))


def test_invariant_to_world_yaw_and_horizontal_shift(make_state, world_yaw):
    sim, ref = make_state(4, seed=3), make_state(4, seed=4, batch=(2,))
    yaw = torch.tensor([0.3, -2.0, 1.0, 3.0])
    shift = torch.tensor([[1.0, 2.0], [-3.0, 0.5], [0.0, 0.0], [10.0, -4.0]])
    moved_sim, moved_ref = world_yaw(sim, yaw, shift), world_yaw(ref, yaw, shift)
    fixed = TeacherObsConfig(rotation_diff="heading")
    assert torch.allclose(teacher_observation(sim, ref, fixed), teacher_observation(moved_sim, moved_ref, fixed), atol=2e-5)
    # the reference code's rotation differences (items 8, 15) are the only yaw-dependent items
    a, b = teacher_observation(sim, ref), teacher_observation(moved_sim, moved_ref)
    sl = teacher_obs_slices()
    yaw_dependent = torch.zeros(1599, dtype=torch.bool)
    yaw_dependent[sl["diff_no_hand_body_rot"]] = True
    yaw_dependent[sl["diff_obj_rot"]] = True
    mask = yaw_dependent.repeat(2)
    assert torch.allclose(a[:, ~mask], b[:, ~mask], atol=2e-5)
    assert not torch.allclose(a[:, mask], b[:, mask], atol=1e-2)


def _upright(n: int = 1) -> BodyState:
    s = BodyState.zeros((n,))
    s.body_pos[:, :, 2] = 1.0
    s.root_pos[:, 2] = 1.0
    return s


def test_heading_frame_positions_velocities_and_root_height():
    sim = _upright()
    q = _yaw(math.pi / 2)  # facing +y: heading-frame x = world y
    sim.root_quat, sim.body_quat = q, q[:, None].expand(1, 52, 4).clone()
    sim.body_pos[0, 5] = torch.tensor([0.0, 1.0, 1.0])  # R_Hip one meter along world +y
    sim.body_lin_vel[0, 7] = torch.tensor([0.0, 0.0, 2.0])
    sim.body_lin_vel[0, 8] = torch.tensor([-1.0, 0.0, 0.0])
    obs = teacher_observation_iter(sim, _upright())
    sl = teacher_obs_slices()
    assert obs[0, sl["root_height"]].item() == pytest.approx(1.0)
    local = obs[0, sl["local_body_pos"]].view(51, 3)
    assert torch.allclose(local[5 - 1], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)  # root row removed
    vel = obs[0, sl["local_body_vel"]].view(52, 3)
    assert torch.allclose(vel[7], torch.tensor([0.0, 0.0, 2.0]), atol=1e-6)
    assert torch.allclose(vel[8], torch.tensor([0.0, 1.0, 0.0]), atol=1e-6)  # world -x is heading +y
    # every body rotation equals the heading: identity in the heading frame -> x=(1,0,0), z=(0,0,1)
    rot = obs[0, sl["local_body_rot"]].view(52, 6)
    assert torch.allclose(rot, torch.tensor([1.0, 0, 0, 0, 0, 1]).expand(52, 6), atol=1e-6)


def test_rotation_difference_item_8_and_reference_rotations_item_11():
    sim, ref = _upright(), _upright()
    h = _yaw(0.7)
    sim.body_quat = h[:, None].expand(1, 52, 4).clone()
    ref.body_quat = h[:, None].expand(1, 52, 4).clone()
    sim.body_quat[0, 10] = quat_mul(h, _yaw(0.4))[0]  # Spine turned 0.4 rad further about z
    obs = teacher_observation_iter(sim, ref)
    sl = teacher_obs_slices()
    diff = obs[0, sl["diff_no_hand_body_rot"]].view(22, 6)
    assert torch.allclose(diff[10], torch.tensor([math.cos(0.4), math.sin(0.4), 0, 0, 0, 1]), atol=1e-6)
    assert torch.allclose(diff[0], torch.tensor([1.0, 0, 0, 0, 0, 1]), atol=1e-6)
    # a pure yaw difference commutes with the heading, so both conventions agree here
    alt = teacher_observation_iter(sim, ref, TeacherObsConfig(rotation_diff="heading"))[0, sl["diff_no_hand_body_rot"]]
    assert torch.allclose(alt.view(22, 6), diff, atol=1e-6)
    refrot = obs[0, sl["local_ref_no_hand_body_rot"]].view(22, 6)
    assert torch.allclose(refrot, torch.tensor([1.0, 0, 0, 0, 0, 1]).expand(22, 6), atol=1e-6)


def test_contact_difference_table():
    ref = torch.tensor([[1.0, 1.0, -1.0, -1.0, 0.0, 0.0]])
    sim = torch.tensor([[0.0, 1.0, 1.0, 0.0, 0.0, 1.0]])
    assert contact_difference(ref, sim).tolist() == [[1.0, 0.0, 1.0, -0.0, 0.0, 0.0]]


def test_ig_transform_and_sign_convention():
    v = torch.tensor([[0.2, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out = ig_transform(v)
    assert out[0, 0].item() == pytest.approx(0.2 / (0.2 + 1e-6) * math.exp(-1.0), rel=1e-6)
    assert torch.all(out[1] == 0)
    sim, ref = _upright(), _upright()
    sim.ig[0, :] = torch.tensor([0.2, 0.0, 0.0])  # body - point: the object point is 0.2 m along -x
    ref.ig[0, :] = torch.tensor([0.2, 0.0, 0.0])
    sl = teacher_obs_slices()
    obs = teacher_observation_iter(sim, ref)
    ig = obs[0, sl["ig"]].view(52, 3)
    assert ig[0, 0].item() == pytest.approx(0.2 / (0.2 + 1e-6) * math.exp(-1.0), rel=1e-6)
    assert torch.allclose(obs[0, sl["diff_key_body_ig"]], torch.zeros(63), atol=1e-7)
    flipped = teacher_observation_iter(sim, ref, TeacherObsConfig(ig_sign=-1.0))[0, sl["ig"]].view(52, 3)
    assert torch.allclose(flipped, -ig)


def test_ref_ig_frame_quirk():
    sim, ref = _upright(), _upright()
    ref.body_quat[:] = _yaw(math.pi / 2)  # reference faces +y, sim faces +x
    sim.ig[0, :] = torch.tensor([0.0, 0.3, 0.0])
    ref.ig[0, :] = torch.tensor([0.0, 0.3, 0.0])  # same world vector
    sl = teacher_obs_slices()
    d_ref = teacher_observation_iter(sim, ref)[0, sl["diff_key_body_ig"]].view(21, 3)
    d_sim = teacher_observation_iter(sim, ref, TeacherObsConfig(ref_ig_frame="sim"))[0, sl["diff_key_body_ig"]].view(21, 3)
    assert torch.allclose(d_sim, torch.zeros(21, 3), atol=1e-6)  # same frame: no difference
    e = math.exp(-1.5)  # |v| = 0.3
    # reference frame: the ref vector reads (0.3, 0, 0) in its own heading, the sim one (0, 0.3, 0)
    assert torch.allclose(d_ref[0], torch.tensor([e, -e, 0.0]), atol=1e-5)


def test_item_10_uses_sim_state_unless_fixed():
    sim, ref = _upright(), _upright()
    ref.body_pos[0, 1] = torch.tensor([0.5, 0.0, 1.0])  # moves the reference L_Hip only
    sl = teacher_obs_slices()
    a = teacher_observation_iter(sim, ref)[0, sl["local_key_body_pos"]].view(21, 3)
    assert torch.allclose(a[0], torch.zeros(3))  # quirk: sim L_Hip sits on the root
    b = teacher_observation_iter(sim, ref, TeacherObsConfig(key_pos_from_reference=True))[0, sl["local_key_body_pos"]]
    assert torch.allclose(b.view(21, 3)[0], torch.tensor([0.5, 0.0, 0.0]))
    d = teacher_observation_iter(sim, ref)[0, sl["diff_key_body_pos"]].view(21, 3)
    assert torch.allclose(d[0], torch.tensor([0.5, 0.0, 0.0]))


def test_object_terms_in_heading_frame():
    sim, ref = _upright(), _upright()
    q = _yaw(math.pi / 2)
    sim.body_quat[:] = q
    sim.obj_lin_vel[0] = torch.tensor([0.0, 1.0, 0.0])
    ref.obj_pos[0] = torch.tensor([0.0, 0.5, 0.0])
    ref.obj_ang_vel[0] = torch.tensor([0.0, 0.0, 3.0])
    sl = teacher_obs_slices()
    obs = teacher_observation_iter(sim, ref)[0]
    assert torch.allclose(obs[sl["local_obj_vel"]], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)
    assert torch.allclose(obs[sl["diff_obj_pos"]], torch.tensor([0.5, 0.0, 0.0]), atol=1e-6)
    assert torch.allclose(obs[sl["diff_obj_ang_vel"]], torch.tensor([0.0, 0.0, 3.0]), atol=1e-6)
    assert torch.allclose(obs[sl["diff_obj_rot"]], torch.tensor([1.0, 0, 0, 0, 0, 1]), atol=1e-6)


def test_reference_frame_indices_clamp_to_last_frame():
    f = reference_frame_indices(torch.tensor([0, 10, 40]), torch.tensor([50, 20, 45]), (1, 16))
    assert f.tolist() == [[1, 16], [11, 19], [41, 44]]


def test_nearest_point_vectors_against_loop():
    g = torch.Generator().manual_seed(0)
    body, pts = torch.randn(2, 5, 3, generator=g), torch.randn(2, 7, 3, generator=g)
    out = nearest_point_vectors(body, pts)
    for i in range(2):
        for b in range(5):
            d = [(body[i, b] - pts[i, p]) for p in range(7)]
            best = min(d, key=lambda v: float(v.norm()))
            assert torch.allclose(out[i, b], best)


def test_rotation_difference_conventions_by_hand():
    """ref = heading (yaw 90 deg), sim = heading * Rx(a): InterMimic gives Ry(-a), the fixed one Rx(a)."""
    a = 0.5
    sim, ref = _upright(), _upright()
    h = _yaw(math.pi / 2)
    rx = quat_from_axis_angle(torch.tensor([[1.0, 0.0, 0.0]]), torch.tensor([a]))
    sim.body_quat[:] = h
    ref.body_quat[:] = h
    sim.body_quat[0, 10] = quat_mul(h, rx)[0]
    sl = teacher_obs_slices()
    im = teacher_observation_iter(sim, ref)[0, sl["diff_no_hand_body_rot"]].view(22, 6)[10]
    fx = teacher_observation_iter(sim, ref, TeacherObsConfig(rotation_diff="heading"))[0, sl["diff_no_hand_body_rot"]]
    c, s = math.cos(a), math.sin(a)
    assert torch.allclose(im, torch.tensor([c, 0.0, s, -s, 0.0, c]), atol=1e-6)  # Ry(-a)
    assert torch.allclose(fx.view(22, 6)[10], torch.tensor([1.0, 0.0, 0.0, 0.0, -s, c]), atol=1e-6)  # Rx(a)


def test_root_height_and_local_root_flags(make_state):
    sim, ref = make_state(2, seed=8), make_state(2, seed=9)
    sl = teacher_obs_slices()
    off = teacher_observation_iter(sim, ref, TeacherObsConfig(root_height_obs=False))
    assert torch.all(off[:, sl["root_height"]] == 0)
    on = teacher_observation_iter(sim, ref)
    assert torch.allclose(on[:, sl["root_height"]].squeeze(-1), sim.body_pos[:, 0, 2])
    world = teacher_observation_iter(sim, ref, TeacherObsConfig(local_root_obs=True))[:, sl["local_body_rot"]]
    from dreamwarp.rotations import quat_to_tan_norm

    assert torch.allclose(world[:, :6], quat_to_tan_norm(sim.root_quat), atol=1e-6)
    assert torch.allclose(world[:, 6:], on[:, sl["local_body_rot"]][:, 6:])
