# SPDX-License-Identifier: MIT
"""Reading a Rerun recording (.rrd) back with Rerun's own reader (``rerun.chunk``), for tests and inspection:
:func:`read_rrd` gives every entity's static and temporal components, :func:`unpack_rgba` Rerun's packed colours.
(Moved out of :mod:`dreamwarp.viz.rerun_log`, which re-exports these names.)"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

ArrayLike = np.ndarray | torch.Tensor | Sequence[float]


@dataclass
class RrdEntity:
    """One entity's data read from an .rrd: ``static[component]`` = instances,
    ``temporal[component]`` = (frames [R] sorted, per-row instances)."""

    static: dict[str, object] = field(default_factory=dict)
    temporal: dict[str, tuple[np.ndarray, list]] = field(default_factory=dict)

    def latest_at(self, component: str, frame: int) -> object:
        """The component's value in effect at ``frame`` (static wins, as in the viewer)."""
        if component in self.static:
            return self.static[component]
        frames, rows = self.temporal[component]
        i = int(np.searchsorted(frames, frame, side="right")) - 1
        if i < 0:
            raise KeyError(f"{component} has no value at or before frame {frame}")
        return rows[i]


def _instances(arr) -> object:
    """A pyarrow array of one row's instances -> numpy ([k, n] for fixed-size lists)."""
    import pyarrow as pa

    if pa.types.is_fixed_size_list(arr.type):
        inner = _instances(arr.flatten())
        return np.asarray(inner).reshape(len(arr), arr.type.list_size, *np.asarray(inner).shape[1:])
    if pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type):
        return [_instances(x.values) for x in arr]
    if pa.types.is_struct(arr.type) or pa.types.is_string(arr.type):
        return arr.to_pylist()
    return arr.to_numpy(zero_copy_only=False)


def read_rrd(path: str | Path, index: str = "frame") -> dict[str, RrdEntity]:
    """Every entity of the first recording in an .rrd (Rerun's own reader, ``rerun.chunk``),
    temporal rows indexed by the ``index`` timeline. For tests and inspection."""
    from rerun.chunk import RrdReader

    out: dict[str, RrdEntity] = {}
    pending: dict[tuple[str, str], list[tuple[np.ndarray, list]]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        rb = chunk.to_record_batch()
        ent = out.setdefault(chunk.entity_path, RrdEntity())
        comps = [n for n in rb.schema.names if ":" in n]
        if chunk.is_static:
            for c in comps:
                ent.static[c] = _instances(rb.column(c)[rb.num_rows - 1].values)
            continue
        if index not in rb.schema.names:
            continue
        frames = rb.column(index).to_numpy()
        for c in comps:
            col = rb.column(c)
            keep = [i for i in range(rb.num_rows) if col[i].is_valid]
            pending.setdefault((chunk.entity_path, c), []).append(
                (frames[keep], [_instances(col[i].values) for i in keep]))
    for (ent, c), parts in pending.items():
        frames = np.concatenate([p[0] for p in parts])
        rows = [r for p in parts for r in p[1]]
        order = np.argsort(frames, kind="stable")
        out[ent].temporal[c] = (frames[order], [rows[i] for i in order])
    return out


def unpack_rgba(packed: ArrayLike) -> np.ndarray:
    """Rerun's packed 0xRRGGBBAA colours [k] -> RGBA uint8 [k, 4]."""
    p = np.asarray(packed, dtype=np.uint32).reshape(-1)
    return np.stack([(p >> s) & 0xFF for s in (24, 16, 8, 0)], axis=-1).astype(np.uint8)
