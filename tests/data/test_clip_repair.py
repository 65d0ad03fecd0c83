# SPDX-License-Identifier: MIT
"""InterMimic's teacher-corrected clip layout (OMOMO_retarget: blank frame 0, requires_grad) read as first-class input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.data.clip import CONTACT, ClipError, load_clip
from dreamwarp.data.clip_repair import BLANK_FRAME0, DETACHED, blank_first_frame
from dreamwarp.data.dataset import load_clips
from dreamwarp.data.synth import default_clips


def _intermimic_file(path: Path, clip, *, blank_contacts: bool = True) -> torch.Tensor:
    """``clip`` written as InterMimic publishes OMOMO_retarget: frame 0 zero but for the contact labels, saved with
    requires_grad. Returns the tensor written."""
    raw = clip.to_tensor().clone()
    contact0 = raw[0, CONTACT].clone()
    raw[0] = 0.0
    if blank_contacts:
        raw[0, CONTACT] = torch.where(contact0 == 0, torch.ones_like(contact0), contact0)  # non-zero labels, as there
    raw.requires_grad_(True)
    torch.save(raw, str(path))
    return raw


def test_blank_frame0_is_dropped_and_named(tmp_path):
    src = default_clips()[0]
    raw = _intermimic_file(tmp_path / f"{src.name}.pt", src)
    assert int((raw[0] != 0).sum()) == CONTACT.stop - CONTACT.start  # only the contact labels, as in the real files
    with pytest.raises(ClipError, match="root quaternion far from unit length at frame 0"):  # as a plain clip it fails
        from dreamwarp.data.clip import clip_from_raw

        clip_from_raw(raw.detach(), src.name)
    clip = load_clip(tmp_path / f"{src.name}.pt")
    assert clip.num_frames == src.num_frames - 1 and clip.source_frame == 1
    assert clip.repairs == (BLANK_FRAME0, DETACHED)
    assert not clip.root_pos.requires_grad and not clip.body_pos.requires_grad
    # frame k of the loaded clip is frame k + 1 of the file (independently: the source clip's frames)
    assert torch.allclose(clip.root_pos, src.root_pos[1:], atol=1e-6)
    assert torch.allclose(clip.body_pos, src.body_pos[1:], atol=1e-6)
    assert torch.equal(clip.contact, src.contact[1:])


def test_only_that_blank_frame_is_repaired(tmp_path):
    src = default_clips()[1]
    raw = src.to_tensor().clone()
    raw[0, 3:7] = 0.0  # a zero root quaternion, but the rest of frame 0 is a real frame: not the InterMimic layout
    assert not blank_first_frame(raw)
    torch.save(raw, str(tmp_path / f"{src.name}.pt"))
    with pytest.raises(ClipError, match="root quaternion far from unit length at frame 0"):
        load_clip(tmp_path / f"{src.name}.pt")
    raw = src.to_tensor().clone()
    raw[0] = 0.0
    raw[5, 3:7] *= 3.0  # blank frame 0 and another broken frame: still an error, counted from the file's frame 1
    torch.save(raw, str(tmp_path / f"{src.name}.pt"))
    with pytest.raises(ClipError, match=r"frame 0 dropped.*root quaternion far from unit length at frame 4"):
        load_clip(tmp_path / f"{src.name}.pt")
    plain = src.to_tensor().clone().requires_grad_(True)  # requires_grad alone: detached, nothing dropped
    torch.save(plain, str(tmp_path / f"{src.name}.pt"))
    clip = load_clip(tmp_path / f"{src.name}.pt")
    assert clip.repairs == (DETACHED,) and clip.source_frame == 0 and clip.num_frames == src.num_frames


def test_data_check_reports_one_line_for_the_set(tmp_path, capsys):
    clips = default_clips()[:3]
    for c in clips:
        _intermimic_file(tmp_path / f"{c.name}.pt", c)
    rc = main(["data", "check", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    lines = [line for line in out.splitlines() if line.startswith("repaired")]
    assert lines == [f"repaired 3 of 3 file(s) on load: {BLANK_FRAME0}; {DETACHED}"]
    rc = main(["data", "check", str(tmp_path), "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and rep["valid"] and rep["total"]["frames"] == sum(c.num_frames - 1 for c in clips)
    assert rep["repaired"] == [lines[0]]
    assert load_clips(tmp_path).repair_lines() == lines


def test_the_published_set_loads(shared_dir):
    """The real InterMimic OMOMO_retarget files of ../shared: every one loads with frame 0 dropped, and frame k matches
    the MoCap clip's frame k + 1 of the same name in length and contact labels."""
    folder = shared_dir / "data" / "omomo_retarget"
    if not folder.is_dir():
        pytest.skip(f"needs {folder} (InterMimic's OMOMO_retarget clips); not present here")
    cs = load_clips(folder)
    assert len(cs.clips) == len(list(folder.glob("*.pt"))) and not cs.skipped
    assert all(c.source_frame == 1 and BLANK_FRAME0 in c.repairs for c in cs.clips)
    mocap = shared_dir / "data" / "omomo" / f"{cs.clips[0].name}.pt"
    if mocap.is_file():
        m = load_clip(mocap)
        c = cs.clips[0]
        assert c.num_frames == m.num_frames - 1
        # the retargeted root stays within 30 cm of the MoCap root frame by frame (measured ~ 5-10 cm)
        assert float((c.root_pos - m.root_pos[1:]).norm(dim=-1).max()) < 0.3


def test_aligned_clips_cut_the_source_to_the_tracked_frames(tmp_path):
    """dataset.aligned_clips: a tracked clip of source_frame s and T frames gets the source's frames [s, s + T), named
    as the tracked clip (also a segment of a repaired clip); a missing or too short source is a ClipError naming it."""
    from dreamwarp.data.dataset import aligned_clips
    from dreamwarp.data.segments import clip_segment

    src = default_clips()[0]
    _intermimic_file(tmp_path / f"{src.name}.pt", src)
    tracked = load_clip(tmp_path / f"{src.name}.pt")  # source_frame 1
    seg = clip_segment(tracked, 10, 30)  # file frames 11 .. 30
    assert seg.source_frame == 11 and seg.name == f"{src.name}@10-30"
    whole, part = aligned_clips([tracked, seg], [src])
    assert (whole.name, whole.num_frames, whole.source_frame) == (src.name, src.num_frames - 1, 1)
    assert torch.equal(whole.body_pos, src.body_pos[1:]) and torch.equal(part.root_pos, src.root_pos[11:31])
    assert part.name == seg.name
    with pytest.raises(ClipError, match="hold no clip 'sub0_box_999'"):
        aligned_clips([dataclasses.replace(tracked, name="sub0_box_999")], [src])
    short = clip_segment(src, 0, 20)
    with pytest.raises(ClipError, match="outside its 20 frames"):
        aligned_clips([tracked], [dataclasses.replace(short, name=src.name)])
