# SPDX-License-Identifier: MIT
"""Solvers in a table (docs/simulator.md#solvers): what the simulator needs to know about each, so that no code branches on
a solver's name (docs/simulator.md#solvers).

A :class:`SolverSpec` gives the factory (the Newton solver with :class:`dreamwarp.sim.config.SimConfig`'s
settings), the coordinate kind it integrates ("generalized": joint coordinates and velocities, body poses by
forward kinematics; "maximal": body poses and twists, joint coordinates recovered by inverse kinematics after
each control step), its contact pipeline ("solver": it detects contacts itself, MuJoCo's, and exports them
into a Newton contact buffer for the contact forces; "newton": Newton's CollisionPipeline collides before every
substep), whether it reports per-world capacity overflow, the persistent buffers a snapshot must carry
(its warm start; empty when they are not reachable) and how many worlds it can simulate.

To add a solver: one :data:`SOLVERS` row.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch

if TYPE_CHECKING:
    import newton

    from dreamwarp.sim.config import SimConfig

COORDINATES = ("generalized", "maximal")
CONTACT_PIPELINES = ("solver", "newton")

# MuJoCo data that carries over between steps (Newton's SolverMuJoCo.reset clears the first five)
MUJOCO_BUFFERS = ("qacc_warmstart", "act", "ctrl", "qfrc_applied", "xfrc_applied", "time")


def _no_buffers(solver: Any) -> dict[str, torch.Tensor]:
    return {}


@dataclass(frozen=True)
class SolverSpec:
    """One solver of the table (see the module docstring)."""

    name: str
    factory: Callable[[SimConfig, newton.Model], Any]  # (cfg, model) -> newton.solvers.SolverBase
    coordinates: str  # "generalized" or "maximal"
    contacts: str  # "solver" or "newton"
    overflow_check: bool  # reports the per-world "overflow" observable (capacities, docs/simulator.md#capacities)
    buffers: Callable[[Any], dict[str, torch.Tensor]] = _no_buffers  # solver -> torch views of its persistent state
    max_worlds: int | None = None  # None: any number
    description: str = ""

    def __post_init__(self) -> None:
        if self.coordinates not in COORDINATES:
            raise ValueError(f"solver {self.name!r}: coordinates must be one of {COORDINATES}, got {self.coordinates!r}")
        if self.contacts not in CONTACT_PIPELINES:
            raise ValueError(f"solver {self.name!r}: contacts must be one of {CONTACT_PIPELINES}, got {self.contacts!r}")

    @property
    def maximal(self) -> bool:
        """Integrates body poses: joint coordinates come from inverse kinematics."""
        return self.coordinates == "maximal"

    @property
    def newton_contacts(self) -> bool:
        """Collides with Newton's CollisionPipeline before every substep."""
        return self.contacts == "newton"


# ---------------------------------------------------------------- factories and buffers

def _mujoco(cfg: SimConfig, model: newton.Model, *, cpu: bool) -> Any:
    import newton

    return newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=cpu, njmax=cfg.njmax, nconmax=cfg.nconmax,
                                      iterations=cfg.iterations, ls_iterations=cfg.ls_iterations, integrator=cfg.integrator,
                                      cone=cfg.cone, impratio=cfg.impratio)


def _mujoco_warp_buffers(solver: Any) -> dict[str, torch.Tensor]:
    """MuJoCo-Warp's persistent arrays (the acceleration warm start ``qacc_warmstart``: dropping it changed the next
    step's joint_q by ~3e-7 and the weights after one PPO iteration by ~4e-4; ``act``, ``ctrl``, applied forces, ``time``)."""
    import warp as wp

    d = solver.mjw_data
    return {name: wp.to_torch(getattr(d, name)) for name in MUJOCO_BUFFERS}


def _mujoco_c_buffers(solver: Any) -> dict[str, torch.Tensor]:
    """The same arrays of MuJoCo C's one MjData (its ``time`` is a host scalar, left alone)."""
    d = solver.mj_data
    return {name: torch.from_numpy(getattr(d, name).reshape(-1)) for name in MUJOCO_BUFFERS if name != "time"}


def _steel(cfg: SimConfig, model: newton.Model) -> Any:
    import newton

    return newton.solvers.SolverSteel(model, articulation_constraint_max=cfg.steel_constraint_max, enable_joint_limits=True,
                                      joint_limit_activation_gap=cfg.steel_limit_gap)


def _xpbd(cfg: SimConfig, model: newton.Model) -> Any:
    import newton

    return newton.solvers.SolverXPBD(model, iterations=4)


SOLVERS: dict[str, SolverSpec] = {s.name: s for s in (
    SolverSpec("mujoco_warp", lambda cfg, model: _mujoco(cfg, model, cpu=False), "generalized", "solver", True,
               _mujoco_warp_buffers, description="MuJoCo-Warp, every device, N worlds; the default"),
    SolverSpec("mujoco_cpu", lambda cfg, model: _mujoco(cfg, model, cpu=True), "generalized", "solver", False,
               _mujoco_c_buffers, max_worlds=1, description="MuJoCo C, one world (fast single-world tests)"),
    SolverSpec("steel", _steel, "generalized", "newton", False,
               description="Newton's reduced-coordinate PGS solver; its warm start is private (restores start cold)"),
    SolverSpec("xpbd", _xpbd, "maximal", "newton", False,
               description="maximal coordinates; constructs and steps, the humanoid collapses with these gains"),
)}


def solver_spec(name: str) -> SolverSpec:
    """The table row of solver ``name``; ValueError naming the choices."""
    try:
        return SOLVERS[name]
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; choose one of {', '.join(SOLVERS)}") from None
