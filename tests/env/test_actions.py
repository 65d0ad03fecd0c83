# SPDX-License-Identifier: MIT
"""PD action mapping (docs/task.md#actions) against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from dreamwarp.assets.smplx import DOF_NAMES
from dreamwarp.env.actions import PdActionMap, actions_to_targets, pd_action_offset_scale
from dreamwarp.env.actions import ActionConfig

D = {n: i for i, n in enumerate(DOF_NAMES)}


def test_reference_scale_multiset_and_zero_offsets():
    offset, scale = pd_action_offset_scale(dtype=torch.float64)
    assert torch.all(offset == 0)
    counts = {}
    for v in scale.tolist():
        key = round(v, 4)
        counts[key] = counts.get(key, 0) + 1
    # B.5: 71 DoF pi; 58 DoF 0.0982 (+-5.625 deg); 22 DoF 0.9708 (+-55.6 deg); 2 DoF 5.0
    assert counts == {round(math.pi, 4): 71, 0.0982: 58, 0.9708: 22, 5.0: 2}
    assert D["L_Knee_z"] == 5 and D["R_Knee_z"] == 17
    assert scale[D["L_Knee_z"]] == 5.0 and scale[D["R_Knee_z"]] == 5.0
    assert scale[D["L_Index3_x"]] == pytest.approx(math.pi)  # offset quirk: range [-90, 5.625] deg
    assert scale[D["L_Index1_x"]] == pytest.approx(math.radians(55.625))


def test_without_quirks():
    offset, scale = pd_action_offset_scale(ActionConfig(offset_quirk=False, knee_quirk=False), dtype=torch.float64)
    assert offset[D["L_Index3_x"]] == pytest.approx(math.radians((-90 + 5.625) / 2))
    assert scale[D["L_Index3_x"]] == pytest.approx(math.radians((5.625 + 90) / 2))
    assert offset[D["R_Thumb3_x"]] == pytest.approx(math.radians((90 - 5.625) / 2))
    assert scale[D["L_Knee_z"]] == pytest.approx(math.pi)


def test_targets_from_actions():
    m = PdActionMap()
    a = torch.zeros(2, 153)
    a[0, D["L_Index1_x"]] = 0.5
    a[0, D["L_Knee_z"]] = -0.2
    a[1, D["L_Hip_y"]] = 3.0  # clamped to 1
    t = m(a)
    assert t[0, D["L_Index1_x"]] == pytest.approx(0.5 * math.radians(55.625), rel=1e-6)
    assert t[0, D["L_Knee_z"]] == pytest.approx(-1.0, rel=1e-6)
    assert t[1, D["L_Hip_y"]] == pytest.approx(math.pi, rel=1e-6)
    assert torch.count_nonzero(t) == 3
    assert torch.allclose(m.inverse(t).clamp(-1, 1), a.clamp(-1, 1), atol=1e-6)
    out = torch.empty(4, 200)[:2, 10:163]  # a strided view, as the simulator's targets are
    m.write(a, out)
    assert torch.equal(out, t)
    with pytest.raises(ValueError, match="153 columns"):
        actions_to_targets(torch.zeros(2, 152), m.offset, m.scale)
