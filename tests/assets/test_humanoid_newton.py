# SPDX-License-Identifier: MIT
"""The Newton humanoid built from the table: layout, drives, masses vs add_mjcf, FK vs torch FK."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
import warp as wp

import newton
from dreamwarp.assets.humanoid_newton import add_humanoid, body_geoms, bone_map
from dreamwarp.assets.kinematics import forward_kinematics, local_quat_from_hinges
from dreamwarp.assets.smplx import BODY_NAMES, DOF_NAMES, SMPLX_BODIES, dof_limits, generic_offsets, pd_gains, total_mass
from dreamwarp.rotations import quat_apply, quat_normalize

wp.config.log_level = wp.LOG_WARNING  # Warp 1.20: quiet is gone; silences module-load lines


@pytest.fixture(scope="module")
def built():
    b = newton.ModelBuilder()
    info = add_humanoid(b)
    return b, info


@pytest.fixture(scope="module")
def mjcf(smplx_xml):
    m = newton.ModelBuilder()
    m.add_mjcf(str(smplx_xml), ignore_names=["floor"], enable_self_collisions=False)
    return m


def _dof_names(builder: newton.ModelBuilder, info) -> list[str]:
    names = []
    axes = {(1.0, 0.0, 0.0): "x", (0.0, 1.0, 0.0): "y", (0.0, 0.0, 1.0): "z"}
    for j in range(info.joint_start + 1, info.joint_start + 52):
        body = builder.joint_label[j].split("/")[-1]
        d0 = builder.joint_qd_start[j]
        for d in range(d0, d0 + 3):
            names.append(f"{body}_{axes[tuple(float(v) for v in builder.joint_axis[d])]}")
    return names


def test_layout_and_names(built):
    b, info = built
    assert (b.body_count, b.joint_count, b.joint_dof_count, b.joint_coord_count, b.shape_count) == (52, 52, 159, 160, 52)
    assert [lbl.split("/")[-1] for lbl in b.body_label] == list(BODY_NAMES)
    assert b.joint_type[0] == newton.JointType.FREE
    assert all(t == newton.JointType.D6 for t in b.joint_type[1:])
    assert _dof_names(b, info) == list(DOF_NAMES)
    assert info.hinge_dof_start == 6 and info.hinge_coord_start == 7


def test_drives_limits_no_passive_springs(built):
    b, info = built
    s = slice(info.hinge_dof_start, info.hinge_dof_start + 153)
    kp, kd = pd_gains(torch.float64)
    lo, hi = dof_limits(torch.float64)
    assert np.array(b.joint_target_ke[s]) == pytest.approx(kp.numpy())
    assert np.array(b.joint_target_kd[s]) == pytest.approx(kd.numpy())
    assert np.all(np.array(b.joint_stiffness[s]) == 0.0) and np.all(np.array(b.joint_damping[s]) == 0.0)
    assert all(m == int(newton.JointTargetMode.POSITION) for m in b.joint_target_mode[s])
    assert np.array(b.joint_limit_lower[s]) == pytest.approx(lo.numpy(), abs=1e-6)
    assert np.array(b.joint_limit_upper[s]) == pytest.approx(hi.numpy(), abs=1e-6)
    assert np.array(b.joint_armature[s]) == pytest.approx(0.02)
    assert all(m == 0.0 for m in b.shape_margin)
    assert all(g < 0 for g in b.shape_collision_group)  # negative group: no self-collision


def test_matches_add_mjcf(built, mjcf):
    b, info = built
    m = mjcf
    assert [lbl.split("/")[-1] for lbl in m.body_label] == list(BODY_NAMES)
    # MJCF D6 labels read "<body>_x_<body>_y_<body>_z": the same DoF order as ours
    mj_dofs = [n for lbl in m.joint_label[1:] for n in re.findall(r"(?:^|_)(.+?_[xyz])(?=_|$)", lbl.split("/")[-1])]
    assert mj_dofs == list(DOF_NAMES)
    assert [tuple(float(v) for v in a) for a in m.joint_axis[6:]] == [tuple(float(v) for v in a) for a in b.joint_axis[6:]]
    s = slice(6, 159)
    # the importer put kp/kd into passive springs; we put them into the drive gains
    assert np.array(b.joint_target_ke[s]) == pytest.approx(np.array(m.joint_stiffness[s]))
    assert np.array(b.joint_target_kd[s]) == pytest.approx(np.array(m.joint_damping[s]))
    assert np.array(b.joint_limit_lower[s]) == pytest.approx(np.array(m.joint_limit_lower[s]), abs=1e-6)
    assert np.array(b.joint_limit_upper[s]) == pytest.approx(np.array(m.joint_limit_upper[s]), abs=1e-6)
    assert np.array(b.body_mass) == pytest.approx(np.array(m.body_mass), rel=1e-2)
    assert sum(b.body_mass) == pytest.approx(total_mass(), rel=1e-6) == pytest.approx(74.07, abs=0.01)
    assert np.array([np.array(x) for x in b.body_inertia]) == pytest.approx(np.array([np.array(x) for x in m.body_inertia]), abs=1e-6)
    assert np.array(b.body_com) == pytest.approx(np.array(m.body_com), abs=1e-6)
    assert np.array(b.joint_X_p)[:, :3] == pytest.approx(np.array(m.joint_X_p)[:, :3], abs=1e-6)
    st, mt = np.array(b.shape_transform), np.array(m.shape_transform)
    assert list(b.shape_type) == list(m.shape_type)
    assert st[:, :3] == pytest.approx(mt[:, :3], abs=1e-6)
    assert np.array(b.shape_scale) == pytest.approx(np.array(m.shape_scale), abs=1e-6)
    # shape axes agree up to sign (a capsule is symmetric about its centre)
    z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(52, 3)
    za, zb = quat_apply(torch.tensor(st[:, 3:], dtype=torch.float64), z), quat_apply(torch.tensor(mt[:, 3:], dtype=torch.float64), z)
    assert torch.minimum((za - zb).norm(dim=1), (za + zb).norm(dim=1)).max() < 1e-5


def _fk_check(offsets: torch.Tensor | None, seed: int) -> float:
    b = newton.ModelBuilder()
    add_humanoid(b, offsets)
    model = b.finalize(device="cpu")
    g = torch.Generator().manual_seed(seed)
    root_pos = torch.randn(3, generator=g, dtype=torch.float64)
    root_quat = quat_normalize(torch.randn(4, generator=g, dtype=torch.float64))
    hinges = (torch.rand(153, generator=g, dtype=torch.float64) * 2 - 1) * 1.2
    q = torch.cat([root_pos, root_quat, hinges]).float()
    model.joint_q.assign(q.numpy())
    state = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state)
    body_q = torch.tensor(state.body_q.numpy(), dtype=torch.float64)
    offs = generic_offsets(torch.float64) if offsets is None else offsets.double()
    pos, quat = forward_kinematics(root_pos, root_quat, local_quat_from_hinges(hinges), offs)
    dq = torch.minimum((body_q[:, 3:] - quat).abs().max(-1).values, (body_q[:, 3:] + quat).abs().max(-1).values)
    return max(float((body_q[:, :3] - pos).abs().max()), float(dq.max()))


@pytest.mark.slow
def test_eval_fk_matches_torch_fk():
    """Newton's D6 x-y-z composition = quat_from_euler_xyz (R = Rx Ry Rz), also with other offsets."""
    assert _fk_check(None, 0) < 2e-5
    g = torch.Generator().manual_seed(1)
    fitted = generic_offsets() * (1.0 + 0.1 * torch.rand(52, 1, generator=g)) + 0.005 * torch.randn(52, 3, generator=g)
    assert _fk_check(fitted, 2) < 2e-5


def test_fitted_offsets_move_joints_and_capsules():
    gen = generic_offsets(torch.float64)
    assert [g for g in body_geoms(gen)] == [b.geom for b in SMPLX_BODIES]  # generic skeleton: table geoms
    fitted = gen.clone()
    fitted[2] *= 1.1  # 10 % longer thigh (L_Knee offset)
    gs = body_geoms(fitted)
    thigh = BODY_NAMES.index("L_Hip")
    m = bone_map(gen[2].numpy(), fitted[2].numpy())
    assert np.allclose(m @ gen[2].numpy(), fitted[2].numpy())
    assert np.allclose(gs[thigh].b, m @ np.array(SMPLX_BODIES[thigh].geom.b))
    assert gs[thigh].size == SMPLX_BODIES[thigh].geom.size
    assert body_geoms(fitted, "table")[thigh] == SMPLX_BODIES[thigh].geom
    b = newton.ModelBuilder()
    info = add_humanoid(b, fitted.float())
    assert np.array(b.joint_X_p[info.joint_start + 2])[:3] == pytest.approx(fitted[2].numpy(), abs=1e-6)
    with pytest.raises(ValueError, match="offsets must be"):
        add_humanoid(newton.ModelBuilder(), torch.zeros(51, 3))
