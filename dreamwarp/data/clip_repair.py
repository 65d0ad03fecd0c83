# SPDX-License-Identifier: MIT
"""Known defects of published clip files that are repaired on load, each named in one line (docs/reference.md).

* **InterMimic's teacher-corrected set** (``OMOMO_retarget``, the clips InterMimic's and DreamMimic's students
  train on): frame 0 of every file is blank but for the per-body contact labels (columns 331:383), so its root
  quaternion has norm 0. InterMimic's loader skips that frame; here it is dropped and the clip starts at the file's
  frame 1 (``HoiClip.source_frame = 1``: frame k of the loaded clip is frame k + 1 of the file and of the MoCap clip
  of the same name). Only frame 0 is ever dropped, and only when it is blank in exactly that way; any other defect
  is a ClipError as before.
* **Tensors saved with autograd history** (``requires_grad=True``: the OMOMO MoCap and the retargeted files): the
  values are detached (no value changes).
"""

from __future__ import annotations

import torch

NUM_COLUMNS = 591  # dreamwarp.data.clip.NUM_COLUMNS (not imported: clip.py imports this module)
CONTACT_COLUMNS = slice(331, 383)  # dreamwarp.data.clip.CONTACT
BLANK_FRAME0 = "frame 0 dropped (blank but for the contact labels, root quaternion of norm 0: InterMimic's OMOMO_retarget layout)"
DETACHED = "requires_grad detached"


def blank_first_frame(x: torch.Tensor) -> bool:
    """Whether frame 0 of a [T, 591] tensor is InterMimic's blank one: every column outside the contact labels is
    exactly zero (the root quaternion among them), while frame 1 has a non-zero root quaternion."""
    if x.dim() != 2 or x.shape[1] != NUM_COLUMNS or x.shape[0] < 3:
        return False
    rest = torch.cat([x[0, :CONTACT_COLUMNS.start], x[0, CONTACT_COLUMNS.stop:]])
    return bool((rest == 0).all()) and float(x[1, 3:7].norm()) > 0.5


def repair_raw(raw: object) -> tuple[object, tuple[str, ...], int]:
    """(repaired object, what was repaired, the file frame the result's frame 0 holds) of a loaded clip object.

    Non-tensors and tensors of another shape come back unchanged (the validation names their problem)."""
    if not isinstance(raw, torch.Tensor):
        return raw, (), 0
    notes: list[str] = []
    x = raw
    if x.requires_grad:
        x = x.detach()
        notes.append(DETACHED)
    first = 0
    if x.is_floating_point() and blank_first_frame(x):
        x, first = x[1:], 1
        notes.insert(0, BLANK_FRAME0)
    return x, tuple(notes), first
