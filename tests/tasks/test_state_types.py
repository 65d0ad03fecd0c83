# SPDX-License-Identifier: MIT
"""BodyState: shape contract, [N, K] reference bundles, conversion from other containers."""

from types import SimpleNamespace

import pytest
import torch

from dreamwarp.tasks.state_types import FIELD_SHAPES, BodyState


def test_zeros_validate_and_identity_quats():
    s = BodyState.zeros((4,)).validate()
    assert s.batch_shape == (4,)
    assert torch.all(s.body_quat[..., 3] == 1) and torch.all(s.body_quat[..., :3] == 0)
    assert s.obj_contact.shape == (4,) and s.ig.shape == (4, 52, 3)


def test_validate_names_the_bad_field():
    s = BodyState.zeros((3,))
    s.joint_q = torch.zeros(3, 152)
    with pytest.raises(ValueError, match=r"joint_q has shape \(3, 152\), expected \(3, 153\)"):
        s.validate("sim")


def test_stack_and_at_round_trip(make_state):
    a, b = make_state(5, seed=1), make_state(5, seed=2)
    ref = BodyState.stack([a, b]).validate()
    assert ref.batch_shape == (5, 2)
    assert torch.equal(ref.at(1).body_pos, b.body_pos)
    assert torch.equal(ref.index(torch.tensor([0, 3])).at(0).ig, a.ig[[0, 3]])
    with pytest.raises(ValueError, match="batch shape"):
        a.at(0)


def test_from_object_takes_same_named_fields_and_requires_missing_ones():
    src = SimpleNamespace(**{k: torch.zeros((2,) + v) for k, v in FIELD_SHAPES.items() if k != "ig"}, frame=torch.zeros(2))
    with pytest.raises(ValueError, match="no field 'ig'"):
        BodyState.from_object(src)
    s = BodyState.from_object(src, ig=torch.ones(2, 52, 3)).validate()
    assert torch.all(s.ig == 1)
