# SPDX-License-Identifier: MIT
"""Simulator settings: one dataclass, every constant with its source.

Sources: InterMimic's settings as docs/task.md states them (the codes B humanoid, C objects, D.1
simulation and control in the comments: docs/task.md#section-codes) and docs/simulator.md (measured
Newton 1.8 facts). Isaac Gym/PhysX numbers that have no MuJoCo counterpart are kept for the other
solvers and marked as such.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from dreamwarp.sim.solvers import SOLVERS as _SOLVER_TABLE
from dreamwarp.sim.solvers import solver_spec

SOLVERS = tuple(_SOLVER_TABLE)  # names of the rows of dreamwarp.sim.solvers.SOLVERS


@dataclass
class SimConfig:
    """Everything the simulator needs to know; saved as JSON next to checkpoints (``to_dict``)."""

    device: str = "cpu"  # "cpu", "cuda:0", ...: reaches Newton, Warp and torch alike (docs/conventions.md#device-rules)
    num_worlds: int = 1
    solver: str = "mujoco_warp"  # docs/simulator.md#solvers: MuJoCo-Warp default; alternatives in SOLVERS
    # the USD stage of one world (humanoid, object, ground, obstacles: dreamwarp.sim.world); None: the default stage
    # (scenes/humanoid_<object>.usda, or the same stage authored for these settings)
    scene: str | None = None

    # timing (InterMimic omomo_train; docs/simulator.md#timing)
    control_dt: float = 1.0 / 30.0  # D.1: sim dt 1/60 x controlFrequencyInv 2 -> policy at 30 Hz = data fps
    substeps: int = 4  # physics dt 1/120 = PhysX's 1/60 with 2 substeps (D.1 omomo_train); 4 per control step
    gravity: float = -9.81  # D.1

    # MuJoCo-Warp (docs/simulator.md#capacities: capacities are per world and not read from MJCF <size>)
    njmax: int = 400  # docs/simulator.md#capacities: ~400 constraint rows per world keeps the box out of the floor
    nconmax: int = 96  # docs/simulator.md#capacities: ~96 contacts per world
    iterations: int = 10  # Newton (solver) iterations; MuJoCo default 100 is for accuracy, RL uses ~10
    ls_iterations: int = 20  # line-search iterations (MuJoCo default 50)
    integrator: str = "implicitfast"  # Newton's SolverMuJoCo default; implicit in joint damping (PD kd)
    cone: str = "pyramidal"  # Newton's default friction cone
    impratio: float = 1.0  # MuJoCo default
    steel_constraint_max: int = 256  # Steel rows per world: 96 (docs/simulator.md#capacities) overflowed here with joint limits on (164 requested)
    steel_limit_gap: float = 0.1  # rad: only limits this close create Steel rows (306 rows if all were active)

    # contacts
    contact_gap: float = 0.02  # m, detection distance beyond the surfaces: D.1 contact_offset 0.02 (Newton's default
    #                            rigid_gap 0.1 floods the per-world contact buffer with distant candidate pairs)

    # materials
    humanoid_friction: float = 1.0  # B.1: omomo.xml gives none -> MuJoCo's default geom friction 1
    ground_friction: float = 0.9  # D.1: ground static/dynamic friction 0.9
    ground_restitution: float = 0.7  # D.1, J.5 (omomo_train). MuJoCo has no restitution: used by steel/xpbd only
    object_friction: float = 0.6  # C: _build_target friction 0.6
    object_restitution: float = 0.05  # C: restitution 0.05 (MuJoCo ignores it)
    object_density: float | None = None  # None: the ObjectAsset's (C: objectDensity 200 in omomo_train)
    object_mass_scale: float = 1.0  # stress tests (x2, x5): multiplies the object's mass and inertia per world
    object_max_hull_vertices: int = 64  # C: V-HACD 64 vertices per hull

    # initial object placement when no reset state is given (object frame -> world)
    object_start_x: float = 1.0  # m in front of the pelvis

    # robustness and speed
    capture_graph: bool = True  # CUDA graph of one control step on GPU (ignored on CPU: docs/simulator.md#cuda-graph)
    nan_guard: bool = True  # reset and count non-finite worlds after every control step
    nan_history: int = 4  # control steps of pre-step state kept per world for debugging
    overflow_check: bool = True  # MuJoCo-Warp per-world capacity overflow bitmask (docs/simulator.md#capacities)
    contact_forces: bool = True  # export contacts + the contact_f observable (contact features, docs/simulator.md#contacts)

    def __post_init__(self) -> None:
        spec = solver_spec(self.solver)  # ValueError naming the choices
        if self.num_worlds < 1:
            raise ValueError(f"num_worlds must be >= 1, got {self.num_worlds}")
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")
        if not (self.control_dt > 0 and math.isfinite(self.control_dt)):
            raise ValueError(f"control_dt must be a positive finite number, got {self.control_dt}")
        if spec.max_worlds is not None and self.num_worlds > spec.max_worlds:
            worlds = "one world" if spec.max_worlds == 1 else f"{spec.max_worlds} worlds"
            raise ValueError(f"solver {self.solver!r} ({spec.description}) simulates {worlds} only "
                             f"(docs/simulator.md#solvers); use one of {', '.join(n for n, s in _SOLVER_TABLE.items() if s.max_worlds is None)}")
        if not self.object_mass_scale > 0:
            raise ValueError(f"object_mass_scale must be > 0, got {self.object_mass_scale}")

    @property
    def physics_dt(self) -> float:
        return self.control_dt / self.substeps

    def to_dict(self) -> dict:
        return asdict(self)
