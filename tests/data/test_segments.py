# SPDX-License-Identifier: MIT
"""Clip segments and still phases: slicing keeps every per-frame field, ranges match a hand-made root path."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.data.clip import ClipError
from dreamwarp.data.dataset import load_clips
from dreamwarp.data.segments import apply_segments, clip_segment, root_speed, still_ranges, still_segments


@pytest.fixture(scope="module")
def clip():
    return load_clips(None).clips[0]


def _with_root_path(clip, xy: torch.Tensor):
    """The clip truncated to len(xy) frames with its root moved along ``xy`` [T, 2]."""
    c = clip_segment(clip, 0, xy.shape[0])
    root = c.root_pos.clone()
    root[:, :2] = xy
    return dataclasses.replace(c, root_pos=root)


def test_segment_slices_every_per_frame_field(clip):
    seg = clip_segment(clip, 10, 40)
    assert seg.num_frames == 30 and seg.name == f"{clip.name}@10-40"
    assert (seg.subject, seg.object_name, seg.fps) == (clip.subject, clip.object_name, clip.fps)
    for f in dataclasses.fields(clip):
        v = getattr(clip, f.name)
        if isinstance(v, torch.Tensor):
            assert torch.equal(getattr(seg, f.name), v[10:40]), f.name


@pytest.mark.parametrize("start,end", [(-1, 10), (5, 5), (0, 10_000), (7, 9)])
def test_segment_rejects_bad_ranges(clip, start, end):
    with pytest.raises(ClipError, match=clip.name):
        clip_segment(clip, start, end)


def test_still_ranges_of_a_hand_made_path(clip):
    # 0-9 walk at 0.9 m/s, 10-39 stand (speed 0), 40-49 walk, 50-59 stand (too short for min_frames 20)
    speed = torch.cat([torch.full((10,), 0.9), torch.zeros(30), torch.full((10,), 0.9), torch.zeros(9)])
    x = torch.cat([torch.zeros(1), torch.cumsum(speed / clip.fps, 0)])  # 60 frames
    c = _with_root_path(clip, torch.stack([x, torch.zeros_like(x)], -1))
    assert torch.allclose(root_speed(c), speed, atol=1e-4)
    # pairs 10..39 are slow -> frames 10..40 are still
    assert still_ranges(c, max_speed=0.15, min_frames=20) == [(10, 41)]
    assert still_ranges(c, max_speed=0.15, min_frames=5) == [(10, 41), (50, 60)]
    assert still_ranges(c, max_speed=1.0, min_frames=20) == [(0, 60)]


def test_still_segments_of_the_embedded_box_clips_do_not_walk():
    boxes = [c for c in load_clips(None).clips if c.object_name == "box"]
    segs = still_segments(boxes)
    assert len(segs) >= len(boxes)  # at least the grasp phase of every clip
    for s in segs:
        assert s.num_frames >= 20 and float(root_speed(s).max()) < 0.15, s.name
    assert apply_segments(boxes, "whole") is boxes
    assert [s.name for s in apply_segments(boxes, "still")] == [s.name for s in segs]


def test_no_still_phase_and_bad_mode_are_errors(clip):
    x = torch.arange(40, dtype=torch.float32) * (1.0 / clip.fps)  # 1 m/s throughout
    walking = _with_root_path(clip, torch.stack([x, torch.zeros_like(x)], -1))
    with pytest.raises(ClipError, match="still phase"):
        still_segments([walking])
    with pytest.raises(ValueError, match="segments"):
        apply_segments([clip], "moving")
    with pytest.raises(ValueError):
        still_ranges(clip, max_speed=0.0)
