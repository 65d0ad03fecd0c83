# SPDX-License-Identifier: MIT
"""Loading clip files and folders (InterAct/OMOMO, InterAct/BEHAVE, ...) into a validated ClipSet."""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import torch

from dreamwarp.data.clip import ClipError, HoiClip, load_clip
from dreamwarp.data.clip_repair import BLANK_FRAME0

log = logging.getLogger(__name__)


@dataclass
class ClipSet:
    """Clips loaded from a file or folder; ``skipped`` lists (path, reason) of rejected files."""

    clips: list[HoiClip]
    skipped: list[tuple[str, str]] = field(default_factory=list)
    source: str = ""

    def repair_lines(self) -> list[str]:
        """One line per distinct repair made on load (:mod:`dreamwarp.data.clip_repair`): how many files, and what."""
        counts: dict[tuple[str, ...], int] = defaultdict(int)
        for c in self.clips:
            if c.repairs:
                counts[c.repairs] += 1
        return [f"repaired {n} of {len(self.clips)} file(s) on load: {'; '.join(r)}" for r, n in counts.items()]

    def by_object(self) -> dict[str, list[HoiClip]]:
        """Clips grouped by object name, sorted by name within each group."""
        groups: dict[str, list[HoiClip]] = defaultdict(list)
        for c in self.clips:
            groups[c.object_name].append(c)
        return {k: sorted(v, key=lambda c: c.name) for k, v in sorted(groups.items())}

    @property
    def object_names(self) -> list[str]:
        return sorted({c.object_name for c in self.clips})

    def select(self, objects: list[str] | None = None, subjects: list[str] | None = None) -> ClipSet:
        """The clips of the given objects and/or subjects (None = all); error if none remain."""
        kept = [c for c in self.clips if (objects is None or c.object_name in objects) and (subjects is None or c.subject in subjects)]
        if not kept:
            raise ClipError(f"{self.source}: no clip matches objects={objects} subjects={subjects}; available objects: {self.object_names}")
        return ClipSet(kept, list(self.skipped), self.source)


def clips_of_object(clips: list[HoiClip], name: str | None, where: str = "the clips") -> tuple[str, list[HoiClip]]:
    """The clips of object ``name`` (None: the only object there is); a clear error otherwise.

    One simulator holds one object type (all worlds of a MuJoCo-Warp model share their shapes).
    """
    objects = sorted({c.object_name for c in clips})
    if name is None:
        if len(objects) != 1:
            raise ClipError(f"{where} hold several objects {objects}: choose one (--object / object_name); "
                            "one simulator simulates one object type")
        name = objects[0]
    chosen = [c for c in clips if c.object_name == name]
    if not chosen:
        raise ClipError(f"no clip of object {name!r} in {where} (objects: {objects})")
    return name, chosen


def aligned_clips(tracked: list[HoiClip], sources: list[HoiClip], where: str = "the MoCap clips") -> list[HoiClip]:
    """For each ``tracked`` clip (a retargeted clip or a segment of one), the frames of the ``sources`` clip of the
    same name that it holds: clip ``n[@a-b]`` of ``source_frame`` s and T frames -> frames [s, s + T) of source ``n``
    (offset by the source's own ``source_frame``), named as the tracked clip, so that two motion libraries built
    from the two lists agree in clip index and frame. ClipError naming the clip when a source is missing or short."""
    by_name = {c.name: c for c in sources}
    out = []
    for c in tracked:
        base = c.name.split("@", 1)[0]
        src = by_name.get(base)
        if src is None:
            raise ClipError(f"{where} hold no clip {base!r} (the tracked clip {c.name!r}'s source): give the MoCap "
                            "data the retargeted clips were made from")
        start = c.source_frame - src.source_frame
        if start < 0 or start + c.num_frames > src.num_frames:
            raise ClipError(f"{c.name}: frames {c.source_frame}..{c.source_frame + c.num_frames - 1} of {base!r} are "
                            f"outside its {src.num_frames} frames in {where}")
        sl = slice(start, start + c.num_frames)
        sliced = {f.name: getattr(src, f.name)[sl] for f in fields(src)
                  if isinstance(getattr(src, f.name), torch.Tensor) and getattr(src, f.name).shape[:1] == (src.num_frames,)}
        out.append(replace(src, name=c.name, source_frame=c.source_frame, **sliced))
    return out


def load_clips(path: str | Path | None = None, device: str | torch.device = "cpu", *, skip_invalid: bool = False) -> ClipSet:
    """Load a ``.pt`` file or every ``*.pt`` in a folder (recursively), validated.

    ``path=None`` gives the embedded procedural default set. A bad file raises ClipError unless
    ``skip_invalid``, in which case it is left out, logged, and listed in ``ClipSet.skipped``.
    Nothing is ever half-loaded: a clip is either fully valid or absent.
    """
    if path is None:
        from dreamwarp.data.synth import default_clips

        return ClipSet([c.to(device) for c in default_clips()], source="<embedded default clips>")
    path = Path(path)
    if path.is_file():
        files = [path]
    elif path.is_dir():
        files = sorted(path.rglob("*.pt"))
        if not files:
            raise ClipError(f"{path}: folder holds no .pt clip files")
    else:
        raise ClipError(f"{path}: no such file or folder")
    clips: list[HoiClip] = []
    skipped: list[tuple[str, str]] = []
    names: dict[str, str] = {}
    for f in files:
        try:
            clip = load_clip(f, device)
            if clip.name in names:
                raise ClipError(f"{f}: duplicate clip name {clip.name!r} (also {names[clip.name]})")
        except ClipError as e:
            if not skip_invalid:
                raise
            log.warning("skipping invalid clip: %s", e)
            skipped.append((str(f), str(e)))
            continue
        names[clip.name] = str(f)
        clips.append(clip)
    if not clips:
        raise ClipError(f"{path}: no valid clip ({len(skipped)} skipped)")
    out = ClipSet(clips, skipped, str(path))
    for line in out.repair_lines():  # one line per set, not per file; detaching alone changes no value: debug
        log.log(logging.INFO if BLANK_FRAME0 in line else logging.DEBUG, "%s: %s", path, line)
    return out
