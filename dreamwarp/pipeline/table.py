# SPDX-License-Identifier: MIT
"""The pipeline's result table: one row per evaluated policy (and object), in the paper's layout
(Succ / Time / E_r / E_o, :mod:`dreamwarp.eval.tables`), read from ``RUN/eval/<name>.json``.

This is the one place the pipeline builds its table; ``dreamwarp table`` (a separate command) may replace
:func:`run_table` once it exists.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dreamwarp.errors import UserError
from dreamwarp.eval.metrics import SummaryRow
from dreamwarp.eval.tables import paper_cell

LABELS = {"teacher": "teacher (privileged)", "student": "student (vision)", "untrained": "untrained student",
          "zero": "zero actions"}


def _row(d: Mapping[str, Any]) -> SummaryRow:
    nan = float("nan")
    num = lambda k: nan if d.get(k) is None else float(d[k])  # NaN is stored as null
    return SummaryRow(clips=int(d["clips"]), success_rate=num("success_rate"), time=num("time"),
                      duration_s=num("duration_s"), e_r_cm=num("e_r_cm"), e_o_cm=num("e_o_cm"))


def _f(x: float, digits: int) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


def format_policy_table(results: Mapping[str, Mapping[str, SummaryRow]], title: str | None = None) -> str:
    """Markdown table, a row per (policy, object): ``results`` policy -> object (and ``all``) -> SummaryRow. With
    one object its row equals ``all`` and only ``all`` is shown."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| policy | object | clips | Succ (%) | Time (steps) | E_r (cm) | E_o (cm) | Succ / Time / E_r / E_o |",
              "|---|---|---:|---:|---:|---:|---:|---|"]
    for name, rows in results.items():
        objects = [k for k in rows if k != "all"]
        shown = ["all"] if len(objects) <= 1 and "all" in rows else objects + (["all"] if "all" in rows else [])
        for obj in shown:
            r = rows[obj]
            label = objects[0] if obj == "all" and len(objects) == 1 else obj
            lines.append(f"| {LABELS.get(name, name)} | {label} | {r.clips} | {_f(r.success_rate, 1)} | {_f(r.time, 2)} | "
                         f"{_f(r.e_r_cm, 1)} | {_f(r.e_o_cm, 1)} | {paper_cell(r)} |")
    return "\n".join(lines) + "\n"


def read_results(eval_dir: Path, names: Sequence[str]) -> dict[str, dict[str, SummaryRow]]:
    """policy -> object -> SummaryRow from ``eval_dir/<name>.json`` (write_json's format)."""
    out: dict[str, dict[str, SummaryRow]] = {}
    for name in names:
        path = eval_dir / f"{name}.json"
        try:
            doc = json.loads(path.read_text())
            out[name] = {obj: _row(row) for obj, row in doc["summary"].items()}
        except FileNotFoundError as e:
            raise UserError(f"{path}: missing (the pipeline's eval stage writes it)") from e
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise UserError(f"{path}: not an evaluation summary ({type(e).__name__}: {e})") from e
    return out


def run_table(run: str | Path, names: Sequence[str]) -> str:
    """The table of a pipeline run folder's evaluations (see the module docstring)."""
    return format_policy_table(read_results(Path(run) / "eval", names),
                               title="evaluation (docs/task.md#evaluation: each clip from its first frame)")


def write_run_table(run: str | Path, names: Sequence[str]) -> Path:
    path = Path(run) / "table.md"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(run_table(run, names))
    tmp.replace(path)
    return path
