# SPDX-License-Identifier: MIT
"""The student's RL-loss weight c_RL over training (DreamMimic III-F, docs/student.md#losses-and-schedule).

    c_RL(it) = final * clip((it - warmup) / ramp, 0, 1)        (ramp = 0: a step to ``final`` after ``warmup``)

DreamMimic: 0 for it <= 5000 (``pcg_rl_warmup_epochs``), then linear over 2000 iterations to 0.10
(``pcg_rl_coef_final``). Iterations count from 0, as :class:`~dreamwarp.learn.algorithms.ppo.PPO.iteration` (the number of
updates done before this one). ``scaled(k)`` shortens both phases for small presets.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RLCoefSchedule:
    """c_RL as a function of the iteration (see the module docstring)."""

    warmup: int = 5000  # G.4 pcg_rl_warmup_epochs: c_RL = 0 up to here
    ramp: int = 2000  # G.4: then a linear rise over 2000 iterations
    final: float = 0.10  # G.4 pcg_rl_coef_final

    def __post_init__(self) -> None:
        if self.warmup < 0 or self.ramp < 0 or self.final < 0:
            raise ValueError(f"RLCoefSchedule: warmup, ramp and final must be >= 0, got {self.warmup}, {self.ramp}, "
                             f"{self.final}")

    def __call__(self, iteration: int) -> float:
        if iteration <= self.warmup:
            return 0.0
        if self.ramp == 0:
            return self.final
        return self.final * min((iteration - self.warmup) / self.ramp, 1.0)

    def scaled(self, factor: float) -> RLCoefSchedule:
        """The same shape with warm-up and ramp multiplied by ``factor`` (rounded; a tiny preset uses e.g. 1e-3)."""
        if factor <= 0:
            raise ValueError(f"RLCoefSchedule.scaled: factor must be > 0, got {factor}")
        return RLCoefSchedule(round(self.warmup * factor), round(self.ramp * factor), self.final)
