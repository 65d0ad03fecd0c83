# SPDX-License-Identifier: MIT
"""Performance-Conditioned Guidance (PCG; DreamMimic III-C, docs/student.md#pcg).

Each env is teacher-driven (m = 1: it executes the teacher's sampled action) or student-driven (m = 0) for a whole
episode; roles are drawn m ~ Bernoulli(rho) at every episode start. Every env step, when both groups are non-empty:

    R_T <- (1 - a) R_T + a mean(r over m = 1),   R_S <- (1 - a) R_S + a mean(r over m = 0)      a = 0.05
    pi = R_S / (R_T + 1e-6),   progress = clip(pi / 0.85, 0, 1)
    rho* = rho_max - progress (rho_max - rho_min),   rho <- clip(0.95 rho + 0.05 rho*, rho_min, rho_max)

with rho_0 = rho_max = 0.80 and rho_min = 0.30. A step with one group empty carries no comparison and changes
nothing (the DreamMimic code does not say what happens then). R_T and R_S start at 0 and are always updated
together, so pi is their ratio from the first step on. Baselines (``mode``): ``"anneal"``, IM-style
rho(it) = clip(1 - max(it - it0, 0) / T, rho_min, rho_init) ("naive annealing", docs/student.md#pcg: InterMimic's
beta schedule capped at PCG's start rho_init 0.8, so that both schedules start from the same teacher ratio; uncapped
it started at 1.0), and ``"fixed"`` (rho = rho_init throughout); the EMAs are kept in every mode, for logging.

Everything stays on the device: no host sync per step (``torch.where`` selects, never a Python ``if`` on a tensor).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

PCG_MODES = ("pcg", "anneal", "fixed")


@dataclass(frozen=True)
class PCGConfig:
    """PCG constants (DreamMimic ``dm_ref_pcg.yaml``, docs/sources.md#student) and the baselines' schedules."""

    mode: str = "pcg"  # "pcg" | "anneal" (naive annealing, Table II) | "fixed"
    rho_max: float = 0.80  # G.4 teacher_ratio max (and 1 - student_ratio min 0.20)
    rho_min: float = 0.30  # G.4 teacher_ratio min
    rho_init: float = 0.80  # G.4: rho starts at rho_max; the constant rho of mode "fixed"; the cap of "anneal"
    reward_ema: float = 0.05  # G.4 pcg_reward_ema (alpha of R_T, R_S)
    ratio_ema: float = 0.05  # G.4 pcg_ratio_ema
    perf_target: float = 0.85  # G.4 pcg_perf_target
    eps: float = 1e-6  # G.4: pi = R_S / (R_T + 1e-6)
    anneal_start: int = 500  # naive-annealing it0 (IM beta schedule, E.1; the paper's values are not given; docs/student.md#pcg)
    anneal_steps: int = 5000  # naive-annealing T

    def __post_init__(self) -> None:
        if self.mode not in PCG_MODES:
            raise ValueError(f"PCGConfig.mode must be one of {PCG_MODES}, got {self.mode!r}")
        if not 0.0 <= self.rho_min <= self.rho_max <= 1.0:
            raise ValueError(f"PCGConfig: need 0 <= rho_min <= rho_max <= 1, got {self.rho_min}, {self.rho_max}")
        lo, hi = (0.0, 1.0) if self.mode == "fixed" else (self.rho_min, self.rho_max)
        if not lo <= self.rho_init <= hi:
            raise ValueError(f"PCGConfig.rho_init {self.rho_init} must lie in [{lo}, {hi}] for mode {self.mode!r}")
        for name in ("reward_ema", "ratio_ema"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"PCGConfig.{name} must be in (0, 1], got {getattr(self, name)}")
        if self.perf_target <= 0 or self.anneal_steps < 1:
            raise ValueError("PCGConfig: perf_target must be > 0 and anneal_steps >= 1")

    def anneal_rho(self, iteration: int) -> float:
        """Naive annealing: clip(1 - max(it - it0, 0) / T, rho_min, rho_init) (it starts where PCG starts)."""
        return min(max(1.0 - max(iteration - self.anneal_start, 0) / self.anneal_steps, self.rho_min), self.rho_init)


class PerformanceGuidance:
    """Per-env roles and the guidance ratio rho of ``num_envs`` envs on ``device``.

    ``teacher_driven`` [N] bool are the roles of the running episodes. Per env step call ``observe(reward)`` (the
    step's rewards, with the roles that produced them), then ``redraw(done)``; per iteration ``set_iteration(it)``
    (mode "anneal" only changes rho there). ``psi_eligible`` = student-driven envs (docs/student.md#reference-buffer-curriculum).
    """

    def __init__(self, cfg: PCGConfig, num_envs: int, device: str | torch.device = "cpu", seed: int = 0) -> None:
        if num_envs < 1:
            raise ValueError(f"PerformanceGuidance: num_envs must be >= 1, got {num_envs}")
        self.cfg, self.num_envs, self.device = cfg, num_envs, torch.device(device)
        z = lambda: torch.zeros((), dtype=torch.float32, device=self.device)  # noqa: E731
        self.rho = z().fill_(cfg.anneal_rho(0) if cfg.mode == "anneal" else cfg.rho_init)
        self.r_teacher, self.r_student = z(), z()  # R_T, R_S
        self.generator = torch.Generator(device=self.device)
        self.teacher_driven = torch.zeros(num_envs, dtype=torch.bool, device=self.device)
        self.seed(seed)

    # ------------------------------------------------------------------ roles
    def seed(self, seed: int) -> None:
        """Reseed the role generator and redraw every env's role with the current rho (before training)."""
        self.generator.manual_seed(seed)
        self.redraw(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))

    def redraw(self, done: torch.Tensor) -> None:
        """m ~ Bernoulli(rho) for the envs in ``done`` [N] bool (their next episode); the others keep theirs.

        Draws N uniforms every call, whatever ends, so the stream does not depend on which envs ended."""
        u = torch.rand(self.num_envs, generator=self.generator, device=self.device)
        self.teacher_driven = torch.where(done, u < self.rho, self.teacher_driven)

    @property
    def student_driven(self) -> torch.Tensor:
        """[N] bool: envs executing the student's action this episode."""
        return ~self.teacher_driven

    @property
    def psi_eligible(self) -> torch.Tensor:
        """[N] bool mask for ``HoiEnv.step(..., psi_eligible=...)``: only student-driven episodes update the
        reference buffer (docs/student.md#reference-buffer-curriculum, DreamMimic ``useStudentRewardCurriculum``)."""
        return ~self.teacher_driven

    # ------------------------------------------------------------------ guidance
    @property
    def ratio(self) -> torch.Tensor:
        """pi = R_S / (R_T + eps) (scalar tensor)."""
        return self.r_student / (self.r_teacher + self.cfg.eps)

    @property
    def progress(self) -> torch.Tensor:
        """clip(pi / perf_target, 0, 1) (scalar tensor; a non-finite pi counts as no progress)."""
        return torch.nan_to_num(self.ratio / self.cfg.perf_target, nan=0.0).clamp(0.0, 1.0)

    @torch.no_grad()
    def observe(self, reward: torch.Tensor) -> None:
        """Fold one env step's rewards [N] into R_T / R_S and (mode "pcg") move rho; nothing changes unless both
        groups are non-empty."""
        c = self.cfg
        if reward.shape != (self.num_envs,):
            raise ValueError(f"PerformanceGuidance.observe: reward must be [{self.num_envs}], got {tuple(reward.shape)}")
        r = reward.to(torch.float32)
        t = self.teacher_driven.to(torch.float32)
        n_t, n_s = t.sum(), (1.0 - t).sum()
        both = (n_t > 0) & (n_s > 0)
        mean_t = (r * t).sum() / n_t.clamp_min(1.0)
        mean_s = (r * (1.0 - t)).sum() / n_s.clamp_min(1.0)
        a = c.reward_ema
        self.r_teacher = torch.where(both, (1.0 - a) * self.r_teacher + a * mean_t, self.r_teacher)
        self.r_student = torch.where(both, (1.0 - a) * self.r_student + a * mean_s, self.r_student)
        if c.mode == "pcg":
            target = c.rho_max - self.progress * (c.rho_max - c.rho_min)
            new = ((1.0 - c.ratio_ema) * self.rho + c.ratio_ema * target).clamp(c.rho_min, c.rho_max)
            self.rho = torch.where(both, new, self.rho)

    def set_iteration(self, iteration: int) -> None:
        """Mode "anneal": rho = anneal_rho(iteration) for the episodes drawn from now on (no-op otherwise)."""
        if self.cfg.mode == "anneal":
            self.rho.fill_(self.cfg.anneal_rho(iteration))

    def stats(self) -> dict[str, torch.Tensor]:
        """Device scalars for logging: rho, R_T, R_S, pi, progress and the teacher-driven fraction of envs."""
        return {"rho": self.rho.clone(), "R_T": self.r_teacher.clone(), "R_S": self.r_student.clone(),
                "pi": self.ratio, "progress": self.progress, "teacher_frac": self.teacher_driven.float().mean()}

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        return {"rho": self.rho.clone(), "r_teacher": self.r_teacher.clone(), "r_student": self.r_student.clone(),
                "teacher_driven": self.teacher_driven.clone(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if tuple(state["teacher_driven"].shape) != (self.num_envs,):
            raise ValueError(f"PerformanceGuidance.load_state_dict: roles for {tuple(state['teacher_driven'].shape)} "
                             f"envs, this run has {self.num_envs}")
        self.rho = state["rho"].to(self.device, torch.float32).clone()
        self.r_teacher = state["r_teacher"].to(self.device, torch.float32).clone()
        self.r_student = state["r_student"].to(self.device, torch.float32).clone()
        self.teacher_driven = state["teacher_driven"].to(self.device, torch.bool).clone()
        self.generator.set_state(state["generator"])
