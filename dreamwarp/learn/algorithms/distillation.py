# SPDX-License-Identifier: MIT
"""Consolidating specialist teachers into one generalist by DAgger-style distillation (docs/training.md#generalist-distillation).

Each env is supervised by the specialist named by its per-env index (InterMimic: the clip's
subject). All teachers run batched with ``torch.func.vmap`` over stacked parameters, each with its
own observation normaliser (inside its :class:`ActorCritic`). Rollout mixing: per env and step the
executed action is the teacher's ``clamp(N(mu_T, sigma_T), +-1)`` with probability
beta = clip(1 - max(it - 500, 0) / 5000, 0, 1), otherwise the student's sample. The supervision
target is the teacher mean: e = mean_batch sum_A (mu_S - mu_T)^2.

Loss schedules (``DistillationConfig.schedule``):

* ``"dagger"``: L = expert_coef * e (pure imitation).
* ``"intermimic"``: the E.1 phases. it <= 5000: L = e; 5000 < it: L = min((it - 5000) / 1000, 1) *
  critic_coef * L_critic + e; it > 6000 and a critic "win streak" >= 3 (explained variance EMA
  ev_ma = 0.99 ev_ma + 0.01 EV >= 0.6, measured for it > 7000): L = min(n / 4000, 1) L_actor +
  critic_coef L_critic + bounds_coef L_bound + e max(1 - n / 4000, 0.1), n counting those updates.
  PPO terms are averaged over student-driven samples only (as DreamMimic's rand_action_mask);
  iterations count from 0 here (rl_games epochs from 1).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap

from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig, bound_loss
from dreamwarp.learn.runners.checkpoint import (
    CheckpointError,
    load_checkpoint,
    require_keys,
)
from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

SCHEDULES = ("dagger", "intermimic")


@dataclass(frozen=True)
class DistillationConfig:
    """Teacher -> student settings; defaults from InterMimic ``omomo_all`` / ``intermimic_agent_distill.py``."""

    student_group: str = "student"
    teacher_group: str = "teacher"
    specialist_group: str = "specialist"  # obs entry [N] long: which teacher supervises each env
    beta_start: int = 500  # beta_t = clip(1 - max(epoch - 500, 0) / 5000, 0, 1)
    beta_decay: int = 5000
    expert_loss_coef: float = 1.0  # expert_loss_coef
    teacher_action_clip: float = 1.0  # teacher action = clamp(sample, +-1)
    schedule: str = "dagger"
    critic_start: int = 5000  # epoch > 5000: critic loss ramps in over 1000 epochs
    critic_ramp: int = 1000
    actor_start: int = 6000  # epoch > 6000 and critic_win_streak >= 3: actor loss on
    ev_start: int = 7000  # explained variance tracked for epoch > 7000
    ev_decay: float = 0.99  # ev_ma = 0.99 ev_ma + 0.01 EV
    ev_threshold: float = 0.6
    win_streak: int = 3
    actor_ramp_updates: int = 4000  # min(n / 4000, 1) and max(1 - n / 4000, 0.1)
    expert_floor: float = 0.1
    ppo: PPOConfig = PPOConfig.student()

    def __post_init__(self) -> None:
        if self.schedule not in SCHEDULES:
            raise ValueError(f"DistillationConfig.schedule must be one of {SCHEDULES}, got {self.schedule!r}")

    def beta(self, iteration: int) -> float:
        """Probability that an env executes the teacher's action at this iteration."""
        return min(max(1.0 - max(iteration - self.beta_start, 0) / self.beta_decay, 0.0), 1.0)


class TeacherEnsemble(nn.Module):
    """Frozen specialist policies evaluated together; ``act(obs [N, D], index [N])`` picks one per env."""

    def __init__(self, teachers: Sequence[ActorCritic]) -> None:
        super().__init__()
        if not teachers:
            raise ValueError("TeacherEnsemble needs at least one teacher")
        shapes = {(t.obs_dim, t.action_dim, t.cfg) for t in teachers}
        if len(shapes) != 1:
            raise ValueError(f"teachers must share obs/action sizes and architecture, got {shapes}")
        self.num_teachers = len(teachers)
        self.obs_dim, self.action_dim = teachers[0].obs_dim, teachers[0].action_dim
        params, buffers = stack_module_state([t.eval() for t in teachers])
        self._names = {"params": sorted(params), "buffers": sorted(buffers)}
        for kind, tensors in (("params", params), ("buffers", buffers)):
            for name, value in tensors.items():
                self.register_buffer(f"{kind}__{name.replace('.', '__')}", value.detach().clone())
        self._base = [copy.deepcopy(teachers[0]).to("meta")]  # a list keeps it out of the module tree

    def _stacked(self, kind: str) -> dict[str, torch.Tensor]:
        return {n: getattr(self, f"{kind}__{n.replace('.', '__')}") for n in self._names[kind]}

    @torch.no_grad()
    def mu_all(self, obs: torch.Tensor) -> torch.Tensor:
        """Every teacher's action mean: [N, D] -> [T, N, A]."""
        base = self._base[0]

        def one(p: dict[str, torch.Tensor], b: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
            return functional_call(base, (p, b), (x,))

        return vmap(one, in_dims=(0, 0, None))(self._stacked("params"), self._stacked("buffers"), obs)

    @torch.no_grad()
    def forward(self, obs: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """Action mean of each env's teacher: [N, D], [N] long -> [N, A]."""
        all_mu = self.mu_all(obs)  # [T, N, A]
        return all_mu.gather(0, index.long()[None, :, None].expand(1, -1, all_mu.shape[-1])).squeeze(0)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, index: torch.Tensor, clip: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu [N, A], clamp(mu + sigma * eps, +-clip) [N, A]) for each env's teacher."""
        mu = self(obs, index)
        kind = "buffers" if "log_std" in self._names["buffers"] else "params"
        std = self._stacked(kind)["log_std"].exp()[index.long()]  # [N, A]
        return mu, (mu + std * torch.randn_like(mu)).clamp(-clip, clip)

    @classmethod
    def from_checkpoints(
        cls,
        paths: Sequence[str | Path],
        obs_dim: int,
        action_dim: int,
        cfg: ActorCriticConfig = ActorCriticConfig(),
        device: str | torch.device = "cpu",
    ) -> TeacherEnsemble:
        """Teachers from runner checkpoints (``state["algorithm"]["policy"]``), in the order of ``paths``."""
        teachers = []
        for p in paths:
            t = ActorCritic(obs_dim, action_dim, cfg)
            state = load_checkpoint(p, map_location=device)
            require_keys(state, p, "algorithm")
            try:
                t.load_state_dict(state["algorithm"]["policy"])
            except (KeyError, RuntimeError, TypeError) as e:
                raise CheckpointError(f"{p}: its policy does not fit a teacher of {obs_dim} observations, {action_dim} "
                                      f"actions and {cfg} ({type(e).__name__}: {str(e).strip().splitlines()[0][:200]})") from e
            teachers.append(t.to(device))
        return cls(teachers)


class Distillation(PPO):
    """Student learner: acts with beta-mixed teacher/student actions, trains on teacher means (+ PPO by schedule)."""

    def __init__(
        self,
        student: ActorCritic,
        teachers: TeacherEnsemble,
        cfg: DistillationConfig,
        num_envs: int,
        device: str | torch.device = "cpu",
    ) -> None:
        if teachers.action_dim != student.action_dim:
            raise ValueError(f"teacher actions have {teachers.action_dim} dims, the student's {student.action_dim}")
        self.dcfg = cfg
        super().__init__(student, dataclasses.replace(cfg.ppo, actor_group=cfg.student_group), num_envs, device)
        self.teachers = teachers.to(self.device)
        self.ev_ma, self.win_streak, self.actor_updates = 0.0, 0, 0

    def _extra_fields(self) -> dict[str, tuple[int, ...]]:
        return {"teacher_mu": (self.policy.action_dim,), "teacher_driven": ()}

    @property
    def beta(self) -> float:
        return self.dcfg.beta(self.iteration)

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        student_actions = super().act(obs)
        t_obs, index = obs[self.dcfg.teacher_group], obs[self.dcfg.specialist_group]
        t_mu, t_act = self.teachers.act(t_obs, index, self.dcfg.teacher_action_clip)
        driven = torch.rand(student_actions.shape[0], device=self.device) < self.beta
        actions = torch.where(driven[:, None], t_act, student_actions)
        p = self._pending
        p["actions"] = actions
        p["log_probs"] = self.policy.log_prob(p["mu"], actions)
        p["teacher_mu"] = t_mu
        p["teacher_driven"] = driven.float()
        return actions

    def minibatch_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg, it = self.dcfg, self.iteration
        if cfg.schedule == "dagger" or it <= cfg.critic_start:
            mu = self.policy.mu(batch["obs"])
            e = ((mu - batch["teacher_mu"]) ** 2).sum(-1).mean()
            return cfg.expert_loss_coef * e, {"expert_loss": e.detach()}
        pcfg = self.cfg
        log_prob, value, mu, _ = self.policy.evaluate(batch["obs"], batch["actions"], batch.get("critic_obs"))
        e = ((mu - batch["teacher_mu"]) ** 2).sum(-1).mean()
        critic = ((batch["returns"] - value) ** 2).mean()
        student = 1.0 - batch["teacher_driven"]
        n_student = student.sum().clamp_min(1.0)
        ratio = torch.exp(log_prob - batch["log_probs"])
        adv = batch["advantages"]
        actor = (torch.max(-adv * ratio, -adv * ratio.clamp(1 - pcfg.clip, 1 + pcfg.clip)) * student).sum() / n_student
        bound = (bound_loss(mu, pcfg.bounds_soft) * student).sum() / n_student
        if it > cfg.ev_start:
            with torch.no_grad():
                ev = 1.0 - (batch["returns"] - value).var(unbiased=False) / (batch["returns"].var(unbiased=False) + 1e-8)
            self.ev_ma = cfg.ev_decay * self.ev_ma + (1 - cfg.ev_decay) * float(ev)  # host sync, late phase only
            self.win_streak = self.win_streak + 1 if self.ev_ma >= cfg.ev_threshold else 0
        if it > cfg.actor_start and self.win_streak >= cfg.win_streak:
            ramp = min(self.actor_updates / cfg.actor_ramp_updates, 1.0)
            fade = max(1.0 - self.actor_updates / cfg.actor_ramp_updates, cfg.expert_floor)
            loss = ramp * actor + pcfg.critic_coef * critic + pcfg.bounds_coef * bound + cfg.expert_loss_coef * e * fade
            self.actor_updates += 1
        else:
            ramp = min((it - cfg.critic_start) / cfg.critic_ramp, 1.0)
            loss = ramp * pcfg.critic_coef * critic + cfg.expert_loss_coef * e
        stats = {"expert_loss": e, "critic_loss": critic, "actor_loss": actor, "bounds_loss": bound}
        return loss, {k: v.detach() for k, v in stats.items()}

    def update(self) -> dict[str, torch.Tensor]:
        out = super().update()
        out["beta"] = torch.tensor(self.dcfg.beta(self.iteration - 1))
        return out

    def state_dict(self) -> dict[str, Any]:
        s = super().state_dict()
        s["distillation"] = {"ev_ma": self.ev_ma, "win_streak": self.win_streak, "actor_updates": self.actor_updates}
        return s

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        d = state["distillation"]
        self.ev_ma, self.win_streak, self.actor_updates = float(d["ev_ma"]), int(d["win_streak"]), int(d["actor_updates"])
