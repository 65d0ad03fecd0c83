# SPDX-License-Identifier: MIT
"""Physical plausibility of clip values: the real OMOMO clips and the embedded ones pass with a wide
margin (ranges measured here independently of the validator), and finite but absurd positions,
rotations and speeds are a ClipError naming the file, the frame and the value."""

from __future__ import annotations

import math

import pytest
import torch

from dreamwarp.data.clip import PLAUSIBLE, ClipError, load_clip, validate_raw
from dreamwarp.data.dataset import load_clips

MARGIN = 5.0  # each bound is at least this many times the largest value of the real and embedded clips
REACH_MARGIN = 2.0  # except the body's reach from the pelvis, which anatomy limits (a human's is about 1.2 m)


def _measured(raws: list[torch.Tensor]) -> dict[str, float]:
    """Largest magnitudes of the bounded quantities, computed with plain loops over bodies and frames."""
    m = {k: 0.0 for k in ("horizontal", "height", "reach", "rotvec", "root_speed", "body_speed", "object_speed", "root_w", "object_w")}
    m["lowest"] = 0.0
    for x in raws:
        x = x.double()
        root, obj = x[:, 0:3], x[:, 318:321]
        for k in range(52):
            pk = x[:, 162 + 3 * k: 165 + 3 * k]
            m["horizontal"] = max(m["horizontal"], float(pk[:, :2].abs().max()))
            m["height"] = max(m["height"], float(pk[:, 2].max()))
            m["lowest"] = min(m["lowest"], float(pk[:, 2].min()))
            m["reach"] = max(m["reach"], float(((pk - root) ** 2).sum(1).sqrt().max()))
            m["body_speed"] = max(m["body_speed"], float(((pk[1:] - pk[:-1]) ** 2).sum(1).sqrt().max() * 30))
        for j in range(51):
            m["rotvec"] = max(m["rotvec"], float(x[:, 9 + 3 * j: 12 + 3 * j].norm(dim=1).max()))
        m["root_speed"] = max(m["root_speed"], float((root[1:] - root[:-1]).norm(dim=1).max() * 30))
        m["object_speed"] = max(m["object_speed"], float((obj[1:] - obj[:-1]).norm(dim=1).max() * 30))
        m["horizontal"] = max(m["horizontal"], float(obj[:, :2].abs().max()))
        m["height"] = max(m["height"], float(obj[:, 2].max()))
        m["lowest"] = min(m["lowest"], float(obj[:, 2].min()))
        for name, q in (("root_w", x[:, 3:7]), ("object_w", x[:, 321:325])):
            q = q / q.norm(dim=1, keepdim=True)
            dots = (q[1:] * q[:-1]).sum(1).abs().clamp(max=1.0)
            m[name] = max(m[name], float((2 * torch.acos(dots)).max() * 30))
    return m


def _check_margin(m: dict[str, float]) -> None:
    b = PLAUSIBLE
    pairs = {"horizontal": b.horizontal, "height": b.height_max, "reach": b.body_reach,
             "root_speed": b.root_speed, "body_speed": b.body_speed, "object_speed": b.object_speed,
             "root_w": b.root_angular_speed, "object_w": b.object_angular_speed}
    for k, bound in pairs.items():
        assert m[k] * (REACH_MARGIN if k == "reach" else MARGIN) <= bound, (k, m[k], bound)
    assert m["rotvec"] < math.pi < b.rotvec_norm  # canonical rotation vectors; the bound allows any up to a full turn
    assert -0.05 < m["lowest"] and b.height_min <= -1.0  # nothing below the floor by more than contact noise; 1 m allowed


def test_real_clips_pass_with_a_wide_margin(omomo_dir):
    paths = sorted(omomo_dir.glob("*.pt"))
    assert len(paths) == 42
    raws = [torch.load(p, weights_only=True).detach().float() for p in paths]
    for p in paths:
        load_clip(p)  # validates, plausibility included
    _check_margin(_measured(raws))


def test_embedded_clips_pass_with_a_wide_margin():
    raws = [c.to_tensor() for c in load_clips(None).clips]
    for i, r in enumerate(raws):
        validate_raw(r, f"embedded {i}")
    _check_margin(_measured(raws))


def _base() -> torch.Tensor:
    return load_clips(None).clips[0].to_tensor().clone()


def _absurd(kind: str) -> tuple[torch.Tensor, str]:
    x = _base()
    if kind == "far":
        x[7:, 162 + 3 * 20: 165 + 3 * 20] += 1e6  # body 20 a thousand km away
        return x, r"body \w+ position x = (999999|1e\+06) m at frame 7"
    if kind == "underground":
        x[3, 2] = -40.0
        return x, r"root position z = -40 m at frame 3"
    if kind == "scattered":
        x[5, 162 + 3 * 30: 165 + 3 * 30] = x[5, 0:3] + torch.tensor([0.0, 4.0, 0.0])  # 4 m from the pelvis, still near the floor
        return x, r"body \w+ is 4 m from the root at frame 5"
    if kind == "teleport":
        x[12:, 0] += 3.0  # root jumps 3 m in one frame: 90 m/s
        x[12:, 162::3][:, :52] += 3.0  # the bodies with it (so the reach check is not what fails)
        return x, r"root speed (8[89]|9[0-2])(\.\d+)? m/s at frames 11-12"
    if kind == "thrown":
        x[20:, 318] += 1.5  # object jumps 1.5 m in one frame: 45 m/s
        return x, r"object speed 4[3-7](\.\d+)? m/s at frames 19-20"
    if kind == "rotvec":
        x[9, 9 + 3 * 4] = 50.0  # joint 5's rotation vector
        return x, r"joint \w+ rotation vector norm 50(\.\d+)? rad at frame 9"
    if kind == "spin":  # a half turn about z between frames 29 and 30: pi x 30 = 94.2 rad/s
        x[:30, 3:7] = torch.tensor([0.0, 0.0, 0.0, 1.0])
        x[30:, 3:7] = torch.tensor([0.0, 0.0, 1.0, 0.0])
        return x, r"root angular speed 94.2\d* rad/s at frames 29-30"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["far", "underground", "scattered", "teleport", "thrown", "rotvec", "spin"])
def test_absurd_values_are_an_error_naming_file_frame_and_value(kind):
    x, message = _absurd(kind)
    with pytest.raises(ClipError, match=r"^clips/sub9_box_000\.pt: " + message):
        validate_raw(x, "clips/sub9_box_000.pt")
    validate_raw(x, "unchecked", bounds=None)  # the format alone is fine: only plausibility fails


def test_load_clip_names_the_file(tmp_path):
    x, _ = _absurd("thrown")
    path = tmp_path / "sub9_box_000.pt"
    torch.save(x, path)
    with pytest.raises(ClipError, match=f"{path}: object speed"):
        load_clip(path)
