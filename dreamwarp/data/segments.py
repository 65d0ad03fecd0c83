# SPDX-License-Identifier: MIT
"""Clip segments: a frame range of a clip as a clip of its own, and the "still" phases of a clip.

A *still* segment is a run of frames in which the reference root moves slower than ``max_speed``
horizontally: the approach is over and the subject bends, reaches, grasps, lifts or puts down in
place. Training on still segments (``TeacherRunConfig.segments = "still"``) isolates the
posture-and-contact part of a task from locomotion, as a curriculum stage. On the CPU it raised the
tiny teacher's return but not its episode length (BENCHMARKS.md, "Teacher learning on the CPU").
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import fields, replace

import torch

from dreamwarp.data.clip import ClipError, HoiClip

SEGMENT_MODES = ("whole", "still")
MIN_SEGMENT_FRAMES = 3  # the env needs a start frame, a next frame and a frame to time out on
STILL_MAX_SPEED = 0.15  # m/s of horizontal root speed below which a frame pair is "still" (our choice)
STILL_MIN_FRAMES = 20  # shortest still run kept (our choice: 2/3 s at 30 fps)


def clip_segment(clip: HoiClip, start: int, end: int) -> HoiClip:
    """Frames ``[start, end)`` of ``clip`` as a new clip named ``<name>@<start>-<end>``.

    Every per-frame tensor is sliced (views, no copy); raises ClipError for an empty or
    out-of-range range or one shorter than ``MIN_SEGMENT_FRAMES``.
    """
    t = clip.num_frames
    if not (0 <= start < end <= t):
        raise ClipError(f"{clip.name}: segment [{start}, {end}) is outside the clip's {t} frames")
    if end - start < MIN_SEGMENT_FRAMES:
        raise ClipError(f"{clip.name}: segment [{start}, {end}) has {end - start} frames, at least {MIN_SEGMENT_FRAMES} are needed")
    sliced = {f.name: getattr(clip, f.name)[start:end] for f in fields(clip)
              if isinstance(getattr(clip, f.name), torch.Tensor) and getattr(clip, f.name).shape[:1] == (t,)}
    return replace(clip, name=f"{clip.name}@{start}-{end}", source_frame=clip.source_frame + start, **sliced)


def root_speed(clip: HoiClip) -> torch.Tensor:
    """Horizontal root speed in m/s between consecutive frames, [T - 1]."""
    return (clip.root_pos[1:, :2] - clip.root_pos[:-1, :2]).norm(dim=-1) * clip.fps


def still_ranges(clip: HoiClip, max_speed: float = STILL_MAX_SPEED, min_frames: int = STILL_MIN_FRAMES) -> list[tuple[int, int]]:
    """Frame ranges ``[start, end)`` of the runs where the root's horizontal speed stays below
    ``max_speed`` (m/s) for at least ``min_frames`` frames, in clip order.

    A frame pair (i, i + 1) below the speed makes both frames still.
    """
    if max_speed <= 0 or min_frames < MIN_SEGMENT_FRAMES:
        raise ValueError(f"need max_speed > 0 and min_frames >= {MIN_SEGMENT_FRAMES}, got {max_speed}, {min_frames}")
    slow = (root_speed(clip) < max_speed).tolist()
    ranges, begin = [], None
    for i, s in enumerate(slow + [False]):
        if s and begin is None:
            begin = i
        elif not s and begin is not None:
            if i + 1 - begin >= min_frames:
                ranges.append((begin, i + 1))
            begin = None
    return ranges


def still_segments(clips: Iterable[HoiClip], max_speed: float = STILL_MAX_SPEED, min_frames: int = STILL_MIN_FRAMES) -> list[HoiClip]:
    """Every still segment of every clip (see :func:`still_ranges`); ClipError if there is none."""
    clips = list(clips)
    out = [clip_segment(c, a, b) for c in clips for a, b in still_ranges(c, max_speed, min_frames)]
    if not out:
        raise ClipError(f"none of the {len(clips)} clips has a still phase of {min_frames}+ frames below {max_speed} m/s")
    return out


def apply_segments(clips: list[HoiClip], mode: str, max_speed: float = STILL_MAX_SPEED, min_frames: int = STILL_MIN_FRAMES) -> list[HoiClip]:
    """``mode`` "whole": the clips unchanged; "still": their still segments."""
    if mode not in SEGMENT_MODES:
        raise ValueError(f"segments must be one of {SEGMENT_MODES}, got {mode!r}")
    return clips if mode == "whole" else still_segments(clips, max_speed, min_frames)
