# SPDX-License-Identifier: MIT
"""The solver table: rows are consistent, names are checked from it, and no simulator code branches on a name."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from dreamwarp.sim.config import SOLVERS, SimConfig
from dreamwarp.sim.solvers import SOLVERS as TABLE
from dreamwarp.sim.solvers import SolverSpec, solver_spec

SIM = Path(__file__).resolve().parents[2] / "dreamwarp" / "sim"


def test_table_rows():
    assert SOLVERS == tuple(TABLE) == ("mujoco_warp", "mujoco_cpu", "steel", "xpbd")
    assert SimConfig().solver == "mujoco_warp" and solver_spec("mujoco_warp").overflow_check
    assert [n for n, s in TABLE.items() if s.maximal] == ["xpbd"]
    assert [n for n, s in TABLE.items() if s.newton_contacts] == ["steel", "xpbd"]
    assert [n for n, s in TABLE.items() if s.max_worlds is not None] == ["mujoco_cpu"]
    with pytest.raises(ValueError, match="unknown solver 'physx'; choose one of mujoco_warp, mujoco_cpu, steel, xpbd"):
        solver_spec("physx")
    with pytest.raises(ValueError, match="coordinates must be one of"):
        SolverSpec("bad", lambda cfg, model: None, "floating", "solver", False)
    with pytest.raises(ValueError, match=r"'mujoco_cpu' \(MuJoCo C, one world.*simulates one world only.*mujoco_warp, steel, xpbd"):
        SimConfig(solver="mujoco_cpu", num_worlds=2)


@pytest.mark.parametrize("module", ["simulator.py", "config.py", "world.py", "state.py", "nan_guard.py"])
def test_no_code_branches_on_a_solver_name(module):
    tree = ast.parse((SIM / module).read_text())
    names = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)} & set(TABLE)
    assert names <= {"mujoco_warp"} if module == "config.py" else not names, f"{module} names solvers {sorted(names)}"
