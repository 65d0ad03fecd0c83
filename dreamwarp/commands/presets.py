# SPDX-License-Identifier: MIT
"""``dreamwarp presets [--json]``: every named preset (teacher, world model, student, pipeline, the student's
ablations and baselines of ``train/presets.py``) with a one-line description.

The ablation registry lives in the source tree's ``train/presets.py`` (beside ``train/teacher.py``), outside the
package: :func:`train_presets` loads it by path. :func:`student_config` is what ``train-student --preset NAME``
builds (a student preset, an entry of the registry on its base, or ``BASE/NAME``), :func:`preset_rows` the paper
row of every preset (``dreamwarp table``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

from dreamwarp.errors import UserError

REGISTRY_FILE = Path(__file__).resolve().parents[2] / "train" / "presets.py"
_MODULE = "dreamwarp_train_presets"


def train_presets(path: Path = REGISTRY_FILE) -> ModuleType:
    """The ``train/presets.py`` module (loaded once); a UserError when the source tree is not beside the package."""
    if _MODULE in sys.modules:
        return sys.modules[_MODULE]
    if not path.is_file():
        raise UserError(f"{path}: missing (the ablation presets live in the source tree's train/presets.py)")
    spec = importlib.util.spec_from_file_location(_MODULE, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[_MODULE] = module  # dataclasses look their module up while the file runs
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[_MODULE]
        raise
    return module


def student_config(name: str, **fields: Any):  # -> StudentRunConfig
    """The StudentRunConfig of student preset ``name`` with top-level ``fields`` (None = not given) set last;
    a UserError listing the choices for an unknown name."""
    try:
        return train_presets().build(name, **fields)
    except KeyError as e:
        raise UserError(str(e.args[0])) from e


def student_preset_name(text: str) -> str:
    """argparse type of ``train-student --preset``: a name :func:`student_config` takes."""
    try:
        names = train_presets().names()
    except UserError as e:
        raise argparse.ArgumentTypeError(str(e)) from e
    if text not in names:
        short = train_presets().names(with_bases=False)
        raise argparse.ArgumentTypeError(f"unknown preset {text!r}; choose one of {', '.join(short)} (BASE/NAME puts "
                                         "an ablation on another base, e.g. tiny/no-latent; dreamwarp presets lists them)")
    return text


def preset_rows() -> dict[str, tuple[str, str]]:
    """(paper row, distill) of every preset name a run's config.json may hold: ``teacher:<name>`` and
    ``student:<name>`` for the base presets, the registry's entries by name (also as ``BASE/NAME``)."""
    tp = train_presets()
    out = {f"{kind}:{name}": row for (kind, name), row in tp.BASE_ROWS.items()}
    for key, p in tp.all_presets().items():
        out[key] = (p.row, p.distill)
    return out


def listing() -> list[dict[str, Any]]:
    """One dict per preset: kind, name, base, changes (dotted fields), description."""
    from dreamwarp.learn.runners.student import STUDENT_PRESETS
    from dreamwarp.learn.runners.teacher_presets import PRESETS as TEACHER_PRESETS
    from dreamwarp.models.wm_config import PRESETS as WM_PRESETS

    tp = train_presets()
    rows: list[dict[str, Any]] = []
    from dreamwarp.learn.runners.dreamer import DREAMER_PRESETS

    for kind, names in (("teacher", TEACHER_PRESETS), ("world-model", WM_PRESETS), ("student", STUDENT_PRESETS),
                        ("dreamer", DREAMER_PRESETS)):
        for name in names:
            rows.append({"kind": kind, "name": name, "base": None, "changes": {},
                         "description": tp.BASE_DESCRIPTIONS.get((kind, name), "")})
    try:
        from dreamwarp.pipeline.presets import PRESETS as PIPELINE_PRESETS
    except ImportError:  # the pipeline is optional here
        PIPELINE_PRESETS = {}
    for name, p in PIPELINE_PRESETS.items():
        rows.append({"kind": "pipeline", "name": name, "base": None, "changes": {},
                     "description": f"dreamwarp pipeline: teacher {p.teacher_preset}, world model {p.wm_preset}, "
                                    f"student {p.student_preset} (reference {p.student_reference}), eval "
                                    f"{p.eval_repeats} run(s) per clip of the student's {p.student_checkpoint} "
                                    "checkpoint"})
    for key, p in tp.all_presets().items():
        rows.append({"kind": p.kind, "name": key, "base": p.base, "changes": _flat(p.overrides),
                     "description": p.description})
    return rows


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) and k == "wm_overrides" else {key: v})
    return out


def _shown(changes: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(list(v) if isinstance(v, tuple) else v)}" for k, v in changes.items()) or "-"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("presets", help="list every preset (teacher, world model, student, ablations) with its "
                                       "description and paper row")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands._args import emit

    rows = listing()
    if args.json:
        emit(json.dumps(rows, indent=2, default=list))
        return 0
    lines = ["| kind | name | base | changes | description |", "|---|---|---|---|---|"]
    lines += [f"| {r['kind']} | {r['name']} | {r['base'] or '-'} | {_shown(r['changes'])} | {r['description']} |"
              for r in rows]
    emit("\n".join(lines))
    emit("\nablations and baselines train on their base (train-student --preset NAME) or on another one "
         "(--preset tiny/NAME)")
    return 0
