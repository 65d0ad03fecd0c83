# SPDX-License-Identifier: MIT
"""Loading clip files and folders (InterAct/OMOMO, InterAct/BEHAVE, ...) into a validated ClipSet."""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import torch

from dreamwarp.data.clip import ClipError, HoiClip, load_clip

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
    for line in out.repair_lines():  # one line per set, not per file
        log.info("%s: %s", path, line)
    return out
