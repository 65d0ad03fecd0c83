# SPDX-License-Identifier: MIT
"""Cross-solver evaluation (docs/task.md#cross-solver-evaluation): a checkpoint trained under one Newton solver, evaluated under another.

The two evaluations are :func:`~dreamwarp.eval.evaluate.evaluate_checkpoint` of the same checkpoint with the same
clips, repeats, seed, mass scale, scene and reference; only the run config's ``solver`` differs. The humanoid keeps
its PD gains and the control and physics steps (:func:`~dreamwarp.eval.evaluate.physics_settings` of both envs must
agree in everything but the solver and the worlds per env, else a RuntimeError names what differs). A solver that
simulates fewer worlds (``mujoco_cpu``: one) runs the (clip, repeat) runs a batch after another
(:func:`~dreamwarp.eval.evaluate.evaluate_policy`), so both tables score the same runs. The differences are the
other solver's row minus the trained one's, per object and ``all``: Succ (percentage points), Time (steps), E_r
and E_o (cm); NaN where either side is NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from dreamwarp.eval.evaluate import EvalReport, eval_worlds, evaluate_checkpoint
from dreamwarp.eval.metrics import SummaryRow

DELTA_FIELDS = ("success_rate", "time", "e_r_cm", "e_o_cm")  # SummaryRow fields: Succ (%), Time, E_r, E_o
# physics_settings keys a comparison holds fixed (the solver and the worlds per env may differ)
HELD_FIXED = ("control_dt", "substeps", "physics_dt", "gravity", "robot", "pd_dofs", "pd_kp_sum", "pd_kd_sum")


@dataclass
class CrossSolverReport:
    """The trained solver's evaluation, the other solver's (None: the same solver was asked for) and
    ``deltas``: row name -> {field of :data:`DELTA_FIELDS`: other - trained}."""

    trained: EvalReport
    other: EvalReport | None
    deltas: dict[str, dict[str, float]]

    @property
    def solvers(self) -> tuple[str, str]:
        """(trained solver, other solver)."""
        other = self.other if self.other is not None else self.trained
        return self.trained.physics["solver"], other.physics["solver"]


def row_deltas(trained: Mapping[str, SummaryRow], other: Mapping[str, SummaryRow]) -> dict[str, dict[str, float]]:
    """``other - trained`` of every :data:`DELTA_FIELDS` value, for the rows (objects, ``all``) of both; rows over
    different clip counts are a ValueError (the two evaluations did not score the same clips)."""
    if list(trained) != list(other):
        raise ValueError(f"the two evaluations have different rows: {list(trained)} vs {list(other)}")
    out: dict[str, dict[str, float]] = {}
    for name, a in trained.items():
        b = other[name]
        if a.clips != b.clips:
            raise ValueError(f"row {name!r}: {a.clips} clips under one solver, {b.clips} under the other")
        out[name] = {f: _minus(getattr(b, f), getattr(a, f)) for f in DELTA_FIELDS}
    return out


def _minus(b: float, a: float) -> float:
    return float("nan") if math.isnan(a) or math.isnan(b) else b - a


def check_same_physics(a: Mapping[str, Any], b: Mapping[str, Any]) -> None:
    """RuntimeError naming every :data:`HELD_FIXED` setting in which two evaluations' physics differ."""
    diff = [f"{k}: {a.get(k)!r} vs {b.get(k)!r}" for k in HELD_FIXED if a.get(k) != b.get(k)]
    if diff:
        raise RuntimeError(f"the {a.get('solver')} and {b.get('solver')} evaluations ran different physics besides the "
                           f"solver ({'; '.join(diff)}): not a cross-solver comparison")


def evaluate_cross_solver(path: str, solver: str, *, worlds: int | None = None, **kw: Any) -> CrossSolverReport:
    """Evaluate checkpoint ``path`` under its run's solver and under ``solver`` (the module docstring); ``kw`` are
    :func:`evaluate_checkpoint`'s other settings, the same for both; ``worlds`` (worlds per env) too. Asking for
    the run's own solver gives its one evaluation (``other`` None). A ``worlds`` request the solver cannot simulate
    is refused before anything runs (UserError)."""
    if "solver" in kw:
        raise TypeError("evaluate_cross_solver: give the solver as its second argument")
    eval_worlds(solver, 1 << 30, worlds)  # an unknown solver or too many worlds: refused before any evaluation
    trained = evaluate_checkpoint(path, worlds=worlds, **kw)
    if trained.physics["solver"] == solver:
        return CrossSolverReport(trained, None, {})
    other = evaluate_checkpoint(path, solver=solver, worlds=worlds, **kw)
    check_same_physics(trained.physics, other.physics)
    if [r.name for r in trained.results] != [r.name for r in other.results]:
        raise RuntimeError(f"{path}: the {solver} evaluation scored other clips than the run's solver's")
    return CrossSolverReport(trained, other, row_deltas(trained.rows, other.rows))
