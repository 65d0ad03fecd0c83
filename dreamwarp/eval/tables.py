# SPDX-License-Identifier: MIT
"""Evaluation tables in the paper's layout ("Succ / Time / E_r / E_o", docs/task.md#evaluation) and CSV/JSON files."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from dreamwarp.eval.metrics import ClipResult, SummaryRow


def _f(x: float, digits: int) -> str:
    return "-" if x is None or math.isnan(x) else f"{x:.{digits}f}"


def paper_cell(row: SummaryRow) -> str:
    """One result cell as in the paper's tables, e.g. ``92.2 / 184.18 / 5.4 / 8.8``."""
    return f"{_f(row.success_rate, 1)} / {_f(row.time, 2)} / {_f(row.e_r_cm, 1)} / {_f(row.e_o_cm, 1)}"


def format_table(rows: Mapping[str, SummaryRow], title: str | None = None) -> str:
    """Markdown table: one line per object and ``all``, columns clips, Succ (%), Time, E_r (cm), E_o (cm), paper cell."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| object | clips | Succ (%) | Time (steps) | E_r (cm) | E_o (cm) | Succ / Time / E_r / E_o |",
              "|---|---:|---:|---:|---:|---:|---|"]
    for name, r in rows.items():
        label = f"**{name}**" if name == "all" else name
        lines.append(
            f"| {label} | {r.clips} | {_f(r.success_rate, 1)} | {_f(r.time, 2)} | {_f(r.e_r_cm, 1)} | {_f(r.e_o_cm, 1)} "
            f"| {paper_cell(r)} |"
        )
    return "\n".join(lines) + "\n"


def _atomic_text(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def write_clip_csv(results: Sequence[ClipResult], path: str | Path) -> Path:
    """Per-clip CSV: name, object, length, steps, success, human_error_cm, object_error_cm, runs."""
    path = Path(path)
    cols = [f.name for f in dataclasses.fields(ClipResult)]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in results:
            w.writerow([getattr(r, c) for c in cols])
    os.replace(tmp, path)
    return path


def _json_safe(x):
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


def write_json(rows: Mapping[str, SummaryRow], results: Sequence[ClipResult], path: str | Path, meta: Mapping | None = None) -> Path:
    """Summary rows and per-clip results as JSON (NaN written as null)."""
    payload = {
        "meta": dict(meta or {}),
        "summary": {k: dataclasses.asdict(v) for k, v in rows.items()},
        "clips": [dataclasses.asdict(r) for r in results],
    }
    return _atomic_text(Path(path), json.dumps(_json_safe(payload), indent=2) + "\n")


def _signed(x: float | None, digits: int) -> str:
    """``+1.25``-style; a difference that rounds to zero shows as ``+0.0`` (not ``-0.0``)."""
    if x is None or math.isnan(x):
        return "-"
    return f"{round(x, digits) + 0.0:+.{digits}f}"


def format_delta_table(deltas: Mapping[str, Mapping[str, float]], clips: Mapping[str, int], title: str | None = None) -> str:
    """Markdown table of cross-solver differences (other - trained): one line per object and ``all``, columns clips,
    Succ (percentage points), Time (steps), E_r (cm), E_o (cm); ``clips`` gives each row's clip count."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| object | clips | dSucc (pp) | dTime (steps) | dE_r (cm) | dE_o (cm) |", "|---|---:|---:|---:|---:|---:|"]
    for name, d in deltas.items():
        label = f"**{name}**" if name == "all" else name
        lines.append(f"| {label} | {clips[name]} | {_signed(d['success_rate'], 1)} | {_signed(d['time'], 2)} "
                     f"| {_signed(d['e_r_cm'], 1)} | {_signed(d['e_o_cm'], 1)} |")
    return "\n".join(lines) + "\n"


def write_cross_json(tables: Mapping[str, tuple[Mapping[str, SummaryRow], Sequence[ClipResult]]],
                     deltas: Mapping[str, Mapping[str, float]], path: str | Path, meta: Mapping | None = None) -> Path:
    """A cross-solver summary: ``meta``, ``solvers`` (solver -> its ``summary`` rows and per-clip ``clips``, the
    trained solver first) and ``delta`` (row -> field -> other - trained); NaN written as null."""
    payload = {
        "meta": dict(meta or {}),
        "solvers": {s: {"summary": {k: dataclasses.asdict(v) for k, v in rows.items()},
                        "clips": [dataclasses.asdict(r) for r in results]} for s, (rows, results) in tables.items()},
        "delta": {k: dict(v) for k, v in deltas.items()},
    }
    return _atomic_text(Path(path), json.dumps(_json_safe(payload), indent=2) + "\n")
