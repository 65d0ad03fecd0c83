# SPDX-License-Identifier: MIT
"""Two references of the same clips compared (dreamwarp.data.reference_compare) against distances known by construction."""

from __future__ import annotations

import dataclasses
import math

import torch

from dreamwarp.assets.robots import get_robot
from dreamwarp.data.reference_compare import compare_clips as _compare_clips
from dreamwarp.data.reference_compare import format_comparison
from dreamwarp.data.synth import default_clips
from dreamwarp.rotations import quat_mul

SHIFT = torch.tensor([0.03, -0.04, 0.0])  # 5 cm on every body
OBJ_SHIFT = torch.tensor([0.0, 0.06, 0.08])  # 10 cm on the object
TURN = math.radians(12.0)


def compare_clips(*args, **kwargs):
    """The comparison over SMPL-X's key bodies (the clip format's)."""
    return _compare_clips(*args, key_body_ids=get_robot("smplx").key_body_ids, **kwargs)


def _theirs(clip, first: int = 1):
    """``clip`` moved by SHIFT (bodies) and OBJ_SHIFT (object), the object turned by TURN about z, from frame ``first``
    on (source_frame = first, as InterMimic's set after its blank frame 0 is dropped)."""
    q = torch.tensor([0.0, 0.0, math.sin(TURN / 2), math.cos(TURN / 2)])
    sl = slice(first, None)
    moved = {f.name: getattr(clip, f.name)[sl] for f in dataclasses.fields(clip)
             if isinstance(getattr(clip, f.name), torch.Tensor)}
    moved["body_pos"] = moved["body_pos"] + SHIFT
    moved["obj_pos"] = moved["obj_pos"] + OBJ_SHIFT
    moved["obj_quat"] = quat_mul(moved["obj_quat"], q.expand_as(moved["obj_quat"]))
    return dataclasses.replace(clip, source_frame=first, **moved)


def test_distances_on_the_common_frames():
    a, b, c = default_clips()[:3]
    ours = [a, dataclasses.replace(b, name="sub0_box_099")]  # the second has no counterpart
    theirs = [_theirs(a), _theirs(c)]
    cmp = compare_clips(ours, theirs, mocap=[a])
    assert [r.name for r in cmp.rows] == [a.name]
    r = cmp.rows[0]
    assert (r.frames, r.first_frame) == (a.num_frames - 1, 1)  # frame 0 of ours has no counterpart
    assert abs(r.key_body_cm - 5.0) < 1e-3 and abs(r.key_body_max_cm - 5.0) < 1e-3
    assert abs(r.object_cm - 10.0) < 1e-3 and abs(r.object_deg - 12.0) < 1e-2
    assert r.ours_vs_mocap_cm < 1e-4 and abs(r.theirs_vs_mocap_cm - 5.0) < 1e-3
    assert cmp.only_ours == ["sub0_box_099"] and cmp.only_theirs == [c.name]
    assert abs(cmp.mean()["key_body_cm"] - 5.0) < 1e-3
    md = format_comparison(cmp, "ours", "OMOMO_retarget")
    assert f"| {a.name} | {a.num_frames - 1} | 5.0 | 5.0 | 10.0 | 12.0 | 0.0 | 5.0 |" in md
    assert "1 clip(s) only in ours, 1 only in OMOMO_retarget" in md


def test_truncated_ours_compares_only_its_frames():
    a = default_clips()[0]
    ours = dataclasses.replace(a, **{f.name: getattr(a, f.name)[:40] for f in dataclasses.fields(a)
                                     if isinstance(getattr(a, f.name), torch.Tensor)})
    r = compare_clips([ours], [_theirs(a)]).rows[0]
    assert (r.frames, r.first_frame) == (39, 1) and r.ours_vs_mocap_cm is None
    far = dataclasses.replace(_theirs(a), source_frame=50)  # no common frame: not compared
    assert compare_clips([ours], [far]).rows == []
