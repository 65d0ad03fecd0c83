# SPDX-License-Identifier: MIT
"""One import direction: ``dreamwarp.eval`` imports ``dreamwarp.learn`` (the runners it loads and evaluates), never the
other way round; the pieces both use (the per-clip tracker and success rule) live below both, in
``dreamwarp.tasks.clip_metrics``, and the layers below (data, env, tasks, models, ...) import neither."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "dreamwarp"
LOWER = ("assets", "data", "env", "kernels", "models", "sim", "tasks")  # the layers below learn and eval


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in a file, at module level or inside functions."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out += [(node.lineno, node.module)]
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            raise AssertionError(f"{path}:{node.lineno}: relative import (the scan below reads absolute ones)")
    return out


def _offenders(packages: tuple[str, ...], forbidden: tuple[str, ...]) -> list[str]:
    bad = []
    for pkg in packages:
        for f in sorted((PACKAGE / pkg).rglob("*.py")):
            for line, mod in _imports(f):
                if any(mod == f"dreamwarp.{x}" or mod.startswith(f"dreamwarp.{x}.") for x in forbidden):
                    bad.append(f"{f.relative_to(PACKAGE.parent)}:{line} imports {mod}")
    return bad


def test_the_scan_sees_imports_inside_functions(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import os\n\ndef g():\n    from dreamwarp.eval.metrics import summarize\n    import dreamwarp.eval\n")
    assert _imports(f) == [(1, "os"), (4, "dreamwarp.eval.metrics"), (5, "dreamwarp.eval")]


def test_learn_never_imports_eval():
    assert _offenders(("learn",), ("eval",)) == []
    assert _offenders(("eval",), ("learn",)), "eval loads the runners: the direction is eval -> learn"


def test_lower_layers_import_neither():
    assert _offenders(LOWER, ("eval", "learn", "commands", "pipeline")) == []


@pytest.mark.slow
def test_importing_every_learn_module_loads_no_eval_module():
    modules = sorted(".".join(f.relative_to(PACKAGE.parent).with_suffix("").parts) for f in (PACKAGE / "learn").rglob("*.py")
                     if f.name != "__init__.py")
    code = ("import importlib, sys\n"
            f"for m in {modules!r}: importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m == 'dreamwarp.eval' or m.startswith('dreamwarp.eval.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
    assert out.stdout.strip() == "[]", out.stdout
    assert "dreamwarp.learn.runners.retarget" in modules and "dreamwarp.learn.runners.student" in modules
