# SPDX-License-Identifier: MIT
"""FK against a plain numpy/scipy chain, joint-coordinate conversion, fitting on real clips."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamwarp.assets import kinematics as K
from dreamwarp.assets.fitting import SubjectSkeletons, exact_rotvec_fk_error, fit_offsets, fk_errors
from dreamwarp.assets.smplx import NUM_BODIES, PARENTS, generic_offsets
from dreamwarp.data.dataset import load_clips


def _numpy_fk(root_pos, root_rot: Rotation, hinge_angles, offsets):
    """Independent FK: scipy intrinsic XYZ per joint, explicit loop over the tree."""
    pos = [root_pos]
    rot = [root_rot]
    for b in range(1, NUM_BODIES):
        p = PARENTS[b]
        local = Rotation.from_euler("XYZ", hinge_angles[3 * (b - 1) : 3 * b])
        pos.append(pos[p] + rot[p].apply(offsets[b]))
        rot.append(rot[p] * local)
    return np.stack(pos), np.stack([r.as_quat() for r in rot])


def test_fk_matches_independent_chain():
    g = torch.Generator().manual_seed(1)
    ang = (torch.rand(153, generator=g, dtype=torch.float64) - 0.5) * 2.0
    root_q = Rotation.from_rotvec([0.1, -0.2, 0.7])
    offs = generic_offsets(torch.float64)
    ref_p, ref_q = _numpy_fk(np.array([0.3, -0.1, 0.9]), root_q, ang.numpy(), offs.numpy())
    p, q = K.forward_kinematics(
        torch.tensor([0.3, -0.1, 0.9], dtype=torch.float64), torch.as_tensor(root_q.as_quat()), K.local_quat_from_hinges(ang), offs
    )
    assert np.allclose(p.numpy(), ref_p, atol=1e-12)
    assert np.allclose(np.abs((q.numpy() * ref_q).sum(-1)), 1.0, atol=1e-12)


def test_joint_coords_round_trip():
    g = torch.Generator().manual_seed(2)
    ang = (torch.rand(4, 153, generator=g, dtype=torch.float64) - 0.5) * 2.4  # |b| < pi/2: unique Euler angles
    _, q = K.forward_kinematics(torch.zeros(4, 3, dtype=torch.float64), torch.tensor([[0, 0, 0, 1.0]] * 4, dtype=torch.float64),
                                K.local_quat_from_hinges(ang), generic_offsets(torch.float64))
    assert torch.allclose(K.joint_coords_from_body_quat(q), ang, atol=1e-9)


def test_unwrap_and_wrap():
    x = torch.tensor([3.0, -3.1, -2.9, 3.1])
    u = K.unwrap_angles(x)
    assert torch.allclose(torch.diff(u), K.wrap_angle(torch.diff(x)))
    assert torch.allclose(K.wrap_angle(u), K.wrap_angle(x))


def test_fk_error_table_on_real_clips(omomo_dir):
    """The issue's figures: ~4.3 cm generic+rotvec, ~2.2 cm fitted+rotvec, ~0 cm fitted+converted."""
    clips = load_clips(omomo_dir).clips
    sk = SubjectSkeletons.fit(clips)
    errs = np.array([list(fk_errors(c, sk.for_subject(c.subject)).values()) for c in clips])
    mean = errs.mean(0)
    assert 3.5 < mean[0] < 5.0 and 1.7 < mean[1] < 2.7 and mean[2] < 0.01
    assert (errs[:, 2] < 0.01).all()
    # the DoF columns are exact local rotations: as quaternions they reproduce the clip too
    assert exact_rotvec_fk_error(clips[0], sk.for_subject(clips[0].subject)) < 0.01


def test_fitted_offsets_differ_from_xml_and_are_subject_specific(omomo_dir):
    clips = load_clips(omomo_dir).clips
    sub2 = fit_offsets([c for c in clips if c.subject == "sub2"])
    sub8 = fit_offsets([c for c in clips if c.subject == "sub8"])
    # docs/sources.md#data-and-humanoid: L_Hip offset in data (-0.024, 0.056, -0.101) vs XML (-0.011, 0.076, -0.095)
    assert (sub2[1] - generic_offsets()[1]).norm() > 0.01
    assert (sub2 - sub8).abs().max() > 1e-3
    assert torch.all(sub2[0] == 0)


def test_fit_offsets_requires_clips():
    with pytest.raises(ValueError):
        fit_offsets([])


def test_unreliable_finger_bones_keep_generic_offsets(omomo_dir):
    """sub8's index-finger bodies are unreliable (docs/task.md#clip-format): their fitted offsets stay generic."""
    clips = [c for c in load_clips(omomo_dir).clips if c.subject == "sub8"]
    sub8 = fit_offsets(clips)
    from dreamwarp.assets.smplx import body_index

    gen = generic_offsets()
    for name in ("L_Index1", "R_Index1"):
        assert torch.allclose(sub8[body_index(name)], gen[body_index(name)])
    # a reliable bone is fitted (differs from the generic skeleton)
    assert (sub8[body_index("L_Hip")] - gen[body_index("L_Hip")]).norm() > 0.005
    # and every fitted key-body bone is within a plausible length of the generic one
    from dreamwarp.assets.smplx import KEY_BODY_IDS

    keys = list(KEY_BODY_IDS)
    ratio = sub8[keys].norm(dim=-1) / gen[keys].norm(dim=-1)
    assert float(ratio.max()) < 1.6 and float(ratio.min()) > 0.5
