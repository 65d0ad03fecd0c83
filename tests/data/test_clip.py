# SPDX-License-Identifier: MIT
"""Clip validation (dreamwarp.data.clip) and folder loading (dreamwarp.data.dataset): every bad input gets
a ClipError naming the file and the problem; the real OMOMO clips load and match docs/task.md#clip-format."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dreamwarp.assets.smplx import NUM_BODIES, PARENTS
from dreamwarp.data import clip as C
from dreamwarp.data.clip import ClipError, clip_from_raw, load_clip, validate_raw
from dreamwarp.data.dataset import load_clips


def _raw(t: int = 6, seed: int = 0) -> torch.Tensor:
    """A valid random [t, 591] clip tensor: unit quaternions, labels in {-1, 0, 1}, flag in {0, 1}."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(t, C.NUM_COLUMNS, generator=g)
    # physically plausible, as validate_raw checks (positions, reach, rotations, speeds): a random still pose, jittered
    n = x.clone()
    x[:, C.ROOT_POS] = torch.tensor([0.0, 0.0, 0.9]) + 0.01 * n[:, C.ROOT_POS]
    x[:, C.BODY_POS] = x[:, C.ROOT_POS].repeat(1, NUM_BODIES) + 0.3 * n[:1, C.BODY_POS] + 0.01 * n[:, C.BODY_POS]
    x[:, C.OBJ_POS] = torch.tensor([0.5, 0.0, 0.3]) + 0.01 * n[:, C.OBJ_POS]
    x[:, C.DOF] = 0.5 * n[:, C.DOF]
    for cols in (C.ROOT_QUAT, C.OBJ_QUAT):
        x[:, cols] = n[:1, cols] + 0.01 * n[:, cols]
    x[:, C.PAD_A] = 0
    x[:, C.PAD_B] = 0
    for cols in (C.ROOT_QUAT, C.OBJ_QUAT):
        x[:, cols] = x[:, cols] / x[:, cols].norm(dim=-1, keepdim=True)
    bq = x[:, C.BODY_QUAT].reshape(t, NUM_BODIES, 4)
    x[:, C.BODY_QUAT] = (bq / bq.norm(dim=-1, keepdim=True)).reshape(t, -1)
    x[:, C.CONTACT] = torch.randint(-1, 2, (t, NUM_BODIES), generator=g).float()
    x[:, C.OBJ_CONTACT] = torch.randint(0, 2, (t,), generator=g).float()
    return x


def _same(a: C.HoiClip, b: C.HoiClip) -> bool:
    """Field-by-field equality of two clips, ``source`` ignored (tensors to 1e-6: re-normalising a unit
    float32 quaternion may move its last bit)."""
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "source":
            continue
        if isinstance(x, torch.Tensor) and not (x.dtype == y.dtype and x.shape == y.shape and torch.allclose(x, y, rtol=0, atol=1e-6)):
            return False
        if not isinstance(x, torch.Tensor) and x != y:
            return False
    return True


def _save(path: Path, raw: object) -> Path:
    torch.save(raw, str(path))
    return path


def test_valid_raw_round_trip_and_layout():
    raw = _raw()
    clip = clip_from_raw(raw, "sub3_box_007")
    assert (clip.subject, clip.object_name, clip.num_frames) == ("sub3", "box", 6)
    assert torch.equal(clip.body_pos, raw[:, 162:318].reshape(6, 52, 3))
    assert torch.equal(clip.contact, raw[:, 331:383]) and torch.equal(clip.obj_contact, raw[:, 330])
    assert torch.allclose(clip.to_tensor(), raw, atol=1e-6)  # the quaternions were already unit
    assert clip.duration == pytest.approx(5 / 30.0)


def test_save_load_round_trip(tmp_path):
    raw = _raw(9, seed=3)
    raw.requires_grad_(True)  # as in the InterMimic files (docs/task.md#clip-format)
    clip = clip_from_raw(raw, "sub1_chair_002")
    clip.save(tmp_path / "sub1_chair_002.pt")
    back = load_clip(tmp_path / "sub1_chair_002.pt")
    assert _same(back, clip)
    assert back.source == str(tmp_path / "sub1_chair_002.pt")
    assert not back.root_pos.requires_grad and back.root_pos.dtype == torch.float32


def test_float64_is_converted():
    clip = clip_from_raw(_raw().double(), "sub0_box_000")
    assert clip.body_quat.dtype == torch.float32


@pytest.mark.parametrize(
    "raw, message",
    [
        ([[0.0] * 591] * 3, "expected one torch.Tensor, found list"),
        ({"motion": torch.zeros(3, 591)}, "expected one torch.Tensor, found dict"),
        (torch.zeros(591), "rank-2"),
        (torch.zeros(2, 3, 591), "rank-2"),
        (torch.zeros(5, 590), "expected 591 columns, found 590"),
        (torch.zeros(1, 591), "at least 2 frames, found 1"),
        (torch.zeros(5, 591, dtype=torch.int64), "floating-point"),
    ],
)
def test_structural_errors(raw, message):
    with pytest.raises(ClipError, match=message) as e:
        validate_raw(raw, "some/file.pt")
    assert str(e.value).startswith("some/file.pt: ")


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_non_finite(value):
    raw = _raw()
    raw[3, 200] = value
    with pytest.raises(ClipError, match=r"1 non-finite values \(NaN or Inf\), first at frame 3, column 200"):
        validate_raw(raw, "f.pt")


@pytest.mark.parametrize(
    "cols, scale, message",
    [
        (C.ROOT_QUAT, 1.1, "root quaternion far from unit length at frame 2"),
        (C.OBJ_QUAT, 0.5, "object quaternion far from unit length at frame 2"),
        (slice(383 + 4 * 7, 383 + 4 * 8), 1.2, "body 7 quaternion far from unit length at frame 2"),
    ],
)
def test_quaternions_far_from_unit(cols, scale, message):
    raw = _raw()
    raw[2, cols] *= scale
    with pytest.raises(ClipError, match=message):
        validate_raw(raw, "f.pt")
    raw[2, cols] /= scale
    raw[2, cols] *= 1.005  # within the tolerance: accepted, then normalised
    clip = clip_from_raw(raw, "sub0_box_000")
    assert torch.allclose(clip.root_quat.norm(dim=-1), torch.ones(6)) and torch.allclose(clip.obj_quat.norm(dim=-1), torch.ones(6))


@pytest.mark.parametrize("value", [0.5, 2.0, -2.0, 1.2])
def test_contact_label_outside_set(value):
    raw = _raw()
    raw[4, 331 + 17] = value
    with pytest.raises(ClipError, match=rf"contact label {value:g} outside \{{-1, 0, 1\}} at frame 4, body 17"):
        validate_raw(raw, "f.pt")


@pytest.mark.parametrize("value", [0.5, -1.0, 2.0])
def test_object_contact_outside_set(value):
    raw = _raw()
    raw[1, 330] = value
    with pytest.raises(ClipError, match=rf"object contact flag {value:g} outside \{{0, 1\}} at frame 1"):
        validate_raw(raw, "f.pt")


def test_labels_within_rounding_are_accepted():
    raw = _raw()
    raw[0, 331] = 1.0 + 1e-4
    raw[0, 330] = 1e-4
    clip = clip_from_raw(raw, "sub0_box_000")
    assert clip.contact[0, 0] == 1.0 and clip.obj_contact[0] == 0.0


def test_truncated_and_missing_files(tmp_path):
    good = _save(tmp_path / "sub0_box_000.pt", _raw(40))
    data = good.read_bytes()
    cut = tmp_path / "sub0_box_001.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ClipError, match="unreadable or truncated file") as e:
        load_clip(cut)
    assert str(e.value).startswith(str(cut))
    junk = tmp_path / "sub0_box_002.pt"
    junk.write_bytes(b"not a torch file at all")
    with pytest.raises(ClipError, match=str(junk)):
        load_clip(junk)
    with pytest.raises(ClipError, match="no such file"):
        load_clip(tmp_path / "sub0_box_404.pt")


def test_file_errors_name_the_file(tmp_path):
    bad = _save(tmp_path / "sub0_box_000.pt", torch.zeros(5, 100))
    with pytest.raises(ClipError, match=rf"^{bad}: expected 591 columns"):
        load_clip(bad)
    badname = _save(tmp_path / "walking.pt", _raw())
    with pytest.raises(ClipError, match="clip name must look like 'sub2_largetable_000'"):
        load_clip(badname)


def test_folder_loading(tmp_path):
    with pytest.raises(ClipError, match="folder holds no .pt clip files"):
        load_clips(tmp_path)
    with pytest.raises(ClipError, match="no such file or folder"):
        load_clips(tmp_path / "nowhere")
    (tmp_path / "a").mkdir()
    _save(tmp_path / "sub1_box_000.pt", _raw(5, 1))
    _save(tmp_path / "a" / "sub1_box_001.pt", _raw(7, 2))
    _save(tmp_path / "sub2_chair_000.pt", _raw(8, 3))
    cs = load_clips(tmp_path)
    assert sorted(c.name for c in cs.clips) == ["sub1_box_000", "sub1_box_001", "sub2_chair_000"]
    groups = cs.by_object()
    assert list(groups) == ["box", "chair"] and [c.name for c in groups["box"]] == ["sub1_box_000", "sub1_box_001"]
    assert [c.name for c in cs.select(subjects=["sub2"]).clips] == ["sub2_chair_000"]
    with pytest.raises(ClipError, match="no clip matches"):
        cs.select(objects=["table"])
    # a single file loads as a one-clip set
    assert [c.name for c in load_clips(tmp_path / "sub2_chair_000.pt").clips] == ["sub2_chair_000"]


def test_bad_file_in_folder_fails_or_is_skipped(tmp_path):
    _save(tmp_path / "sub1_box_000.pt", _raw(5, 1))
    _save(tmp_path / "sub1_box_001.pt", _raw(6, 2))
    bad = _save(tmp_path / "sub1_box_002.pt", {"not": "a tensor"})
    raw = _raw(6, 4)
    raw[2, 5] = float("nan")
    nan = _save(tmp_path / "sub1_chair_000.pt", raw)
    with pytest.raises(ClipError, match=rf"{bad}: expected one torch.Tensor, found dict"):
        load_clips(tmp_path)
    cs = load_clips(tmp_path, skip_invalid=True)
    assert sorted(c.name for c in cs.clips) == ["sub1_box_000", "sub1_box_001"]  # nothing half-loaded
    assert [p for p, _ in cs.skipped] == [str(bad), str(nan)]
    assert "found dict" in cs.skipped[0][1] and "non-finite" in cs.skipped[1][1]


def test_duplicate_names_and_all_invalid(tmp_path):
    (tmp_path / "x").mkdir()
    _save(tmp_path / "sub1_box_000.pt", _raw())
    _save(tmp_path / "x" / "sub1_box_000.pt", _raw())
    with pytest.raises(ClipError, match="duplicate clip name 'sub1_box_000'"):
        load_clips(tmp_path)
    other = tmp_path / "bad"
    other.mkdir()
    _save(other / "sub1_box_000.pt", torch.zeros(1, 591))
    with pytest.raises(ClipError, match=r"no valid clip \(1 skipped\)"):
        load_clips(other, skip_invalid=True)


# ---- the real OMOMO clips (skipped without ../shared) ----

OMOMO_COUNTS = {"largebox": 4, "largetable": 14, "plasticbox": 5, "smallbox": 5, "suitcase": 6, "woodchair": 8}
OMOMO_FRAMES = {"largebox": 590, "largetable": 2759, "plasticbox": 638, "smallbox": 693, "suitcase": 1346, "woodchair": 1930}


@pytest.fixture(scope="module")
def omomo(omomo_dir):
    return load_clips(omomo_dir)


def test_real_clips_counts(omomo):
    groups = omomo.by_object()
    assert {k: len(v) for k, v in groups.items()} == OMOMO_COUNTS
    assert {k: sum(c.num_frames for c in v) for k, v in groups.items()} == OMOMO_FRAMES
    assert sum(c.num_frames for c in omomo.clips) == 7956 and not omomo.skipped
    assert {c.subject for c in groups["largetable"] + groups["woodchair"]} == {"sub2"}
    assert {c.subject for k in ("largebox", "plasticbox", "smallbox", "suitcase") for c in groups[k]} == {"sub8"}


def test_real_clips_rotvec_columns_are_local_rotations(omomo):
    """docs/task.md#clip-format: DoF columns = rotvec(inv(q_parent) q_child) of the body quaternions (xyzw)."""
    parents = np.array(PARENTS[1:])
    worst = 0.0
    for c in omomo.clips:
        q = c.body_quat.double().numpy().reshape(-1, 4)
        t = c.num_frames
        rots = Rotation.from_quat(q)
        idx = np.arange(t * NUM_BODIES).reshape(t, NUM_BODIES)
        child = rots[idx[:, 1:].ravel()]
        parent = rots[idx[:, parents].ravel()]
        rv = (parent.inv() * child).as_rotvec().reshape(t, -1)
        worst = max(worst, float(np.abs(rv - c.dof_rotvec.double().numpy()).max()))
        assert torch.equal(c.root_pos, c.body_pos[:, 0]) or torch.allclose(c.root_pos, c.body_pos[:, 0], atol=1e-6)
        assert torch.allclose((c.root_quat * c.body_quat[:, 0]).sum(-1).abs(), torch.ones(t), atol=1e-5)
    assert worst < 1e-5
