# SPDX-License-Identifier: MIT
"""The DreamMimic student learner (docs/student.md#env-loop to #world-model-in-the-loop): DAgger action matching with
Performance-Conditioned Guidance, a low-weight PPO regulariser after a warm-up, multi-step latent distillation, and
the world model filtering (and training on) the student's own experience.

Per control step (``act`` -> env.step -> ``process_env_step``; the :class:`~dreamwarp.learn.runners.on_policy.Algorithm`
protocol):

1. phi_t = filter(prop = [proprio, goal], image, a_{t-1} executed, is_first) (:class:`OnlineWorldModel`); z_t
   = (h_t, s_t) is stored for the latent distillation.
2. Student: c_t = [proprio, goal, phi_t] -> mu_S, a_S ~ N(mu_S, sigma). Teacher (``teacher`` group, one of the
   :class:`TeacherEnsemble`'s teachers per env by the ``specialist`` group, or teacher 0 without it): mu_T and
   a_T = clamp(N(mu_T, sigma_T), +-1).
3. Executed a = m ? a_T : a_S with the env's role m of this episode (:class:`PerformanceGuidance`).
4. After the step: truncations bootstrapped with V of the terminal observation (its phi from a non-committing
   filter step on ``info["final_obs"]``, sanitised; ``bootstrap_features="pre_step"`` reuses phi_t instead, as
   DreamMimic does), selected with ``torch.where`` (as :class:`~dreamwarp.learn.algorithms.ppo.PPO`); PCG update with the raw
   step rewards; roles redrawn for ended envs; the world model's replay gets the terminal and new records.

Update, per minibatch (c_RL from :class:`RLCoefSchedule`)::

    L = c w_a * mean_all sum_A (mu_S - mu_T)^2 + L_latent + c_RL (L_actor + 5 L_critic + 10 L_bound)

with actor and bound averaged over student-driven samples only, the critic over all (G.4, rand_action_mask), and
L_latent = latent_distillation_loss (H 3, lambda_stoch 0.1, coef 0.1) from the stored z_t through the frozen
prior, over rows that are not an episode's first (is_first rows: their teacher action is replaced by the student's
own, detached, so their distance and gradient are exactly 0, and the mean is taken over the other rows). Dropout:
the supervised terms use the policy's dropout forward (``imitation_dropout``), the PPO terms its deterministic one,
the same the rollout used, so the ratio is exactly 1 on unchanged weights (see
:mod:`dreamwarp.models.student_policy`). For the same reason the policy's observation normaliser is held fixed during
a rollout and its update: it takes its first statistics from the run's first observation, then merges each
rollout's observations after that rollout's update. (Updating it every step before acting, as PPO does, changes the
normalised inputs between the rollout's log-probs and the update's: the ratio then differed from 1 by up to 0.53 at
the first minibatch on the tiny test setup.) With c_RL = 0 the PPO terms are not computed. After the policy's
mini-epochs the world model takes its due gradient steps (G.3); phi is detached and the policy never updates it.

The env must provide the groups ``proprio`` [N, 1041], ``goal`` [N, 154], ``image`` [N, 2, 32, 32] (camera on),
``privileged`` [N, 170] (world-model targets only), ``teacher`` [N, 3198], optionally ``specialist`` [N] long, and
``info["final_obs"]`` with the same groups. ``psi_eligible`` is the mask for ``HoiEnv.step(..., psi_eligible=)``.

Baselines (docs/student.md#direct-visual-students). ``world_model=None`` makes phi the flattened image (:class:`ImageFeatures`; a
:class:`~dreamwarp.models.direct_student.DirectStudentPolicy` embeds it with its own encoder, which the losses train);
there is no latent distillation and no world-model step. ``signal`` chooses the training signal: ``"dagger+rl"``
(the loss above), ``"dagger"`` (the action matching and the latent distillation only, c_RL = 0 throughout: no PPO
term), ``"rl"`` (PPO on the task reward from the start with c_RL = ``rl_only_coef``, every env student-driven, no
teacher action in any loss; the teacher still runs, its means are stored but unread).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch

from dreamwarp.learn.algorithms.distillation import TeacherEnsemble
from dreamwarp.learn.algorithms.image_features import ImageFeatures
from dreamwarp.learn.algorithms.pcg import PCGConfig, PerformanceGuidance
from dreamwarp.learn.algorithms.ppo import PPO, PPOConfig, bound_loss
from dreamwarp.learn.algorithms.rl_schedule import RLCoefSchedule
from dreamwarp.learn.world_model.online import (
    OnlineWMConfig,
    OnlineWorldModel,
    _finite,
    _group,
)
from dreamwarp.models.latent_distillation import (
    LatentDistillConfig,
    latent_distillation_loss,
)
from dreamwarp.models.rssm import RSSMState
from dreamwarp.models.student_policy import StudentPolicy
from dreamwarp.models.world_model import WorldModel

BOOTSTRAP_FEATURES = ("filter", "pre_step")
SIGNALS = ("dagger+rl", "dagger", "rl")  # docs/student.md#losses-and-schedule regimes: DAgger + RL (DreamMimic), DAgger only, RL only


@dataclass(frozen=True)
class StudentDistillationConfig:
    """Student learner settings; defaults = DreamMimic (docs/student.md#losses-and-schedule)."""

    # E.2: 1024 envs, horizon 16, minibatch 4096 (the script's override), 6 mini-epochs, Adam 2e-5, gamma 0.99,
    # lambda 0.95, clip 0.2, critic 5, bounds 10, no grad clip, advantages normalised over the batch
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig.student(minibatch_size=4096))
    pcg: PCGConfig = field(default_factory=PCGConfig)  # G.4
    rl: RLCoefSchedule = field(default_factory=RLCoefSchedule)  # G.4 c_RL ramp
    latent: LatentDistillConfig = field(default_factory=LatentDistillConfig)  # G.4: coef 0.1 (0 = ablation), H 3
    wm: OnlineWMConfig = field(default_factory=OnlineWMConfig)  # G.3
    action_coef: float = 1.0  # G.4: c * w_a = 1 (sup_coef 1.0, pcg_anneal_sup false)
    imitation_dropout: bool = True  # ours: dropout regularises the supervised terms only (module docstring)
    teacher_action_clip: float = 1.0  # E.1: teacher action = clamp(sample, +-1)
    bootstrap_features: str = "filter"  # docs/student.md#env-loop: phi of the terminal obs; "pre_step" = DreamMimic
    teacher_group: str = "teacher"
    specialist_group: str = "specialist"  # [N] long: which teacher supervises each env (absent: teacher 0)
    signal: str = "dagger+rl"  # training signal: dagger+rl (DreamMimic), dagger (no PPO), rl (PPO only, no teacher)
    rl_only_coef: float = 1.0  # ours: c_RL of signal "rl" from the first iteration (the PPO loss alone)

    def __post_init__(self) -> None:
        if self.bootstrap_features not in BOOTSTRAP_FEATURES:
            raise ValueError(f"StudentDistillationConfig.bootstrap_features must be one of {BOOTSTRAP_FEATURES}, got "
                             f"{self.bootstrap_features!r}")
        if self.signal not in SIGNALS:
            raise ValueError(f"StudentDistillationConfig.signal must be one of {SIGNALS}, got {self.signal!r}")
        if self.rl_only_coef <= 0:
            raise ValueError(f"StudentDistillationConfig.rl_only_coef must be > 0, got {self.rl_only_coef}")
        if self.action_coef < 0:
            raise ValueError(f"StudentDistillationConfig.action_coef must be >= 0, got {self.action_coef}")


class StudentDistillation(PPO):
    """The vision student's algorithm (see the module docstring); drives a :class:`StudentPolicy` with PPO's
    storage, minibatches and optimiser.

    Args:
        policy: the student (its phi inputs must fit the world model's features).
        world_model: the world model (warm-started from ``train-wm``; trained on or frozen by ``cfg.wm``); None for a
            direct student (phi = the flattened image, ``policy`` a DirectStudentPolicy).
        teachers: the frozen teacher(s).
        cfg: the settings.
        num_envs: N.
    """

    def __init__(self, policy: StudentPolicy, world_model: WorldModel | None, teachers: TeacherEnsemble,
                 cfg: StudentDistillationConfig, num_envs: int, device: str | torch.device = "cpu") -> None:
        pc = policy.cfg
        wm_actions = pc.action_dim if world_model is None else world_model.cfg.action_dim
        if not (pc.action_dim == teachers.action_dim == wm_actions):
            raise ValueError(f"action sizes differ: student {pc.action_dim}, teachers {teachers.action_dim}, world "
                             f"model {wm_actions}")
        if world_model is None and not hasattr(policy, "encoder"):
            raise ValueError("StudentDistillation without a world model needs a policy with an image encoder "
                             "(DirectStudentPolicy)")
        if world_model is not None and (pc.latent_dim, pc.latent_dim + pc.pred_dim) != (
                world_model.latent_feature_dim, world_model.feature_dim):
            raise ValueError(f"the student reads a latent of {pc.latent_dim} and {pc.pred_dim} predictions, the world "
                             f"model gives phi of {world_model.feature_dim} with a latent of "
                             f"{world_model.latent_feature_dim} (StudentPolicyConfig.for_world_model builds a fitting one)")
        self.scfg = cfg
        self.direct = world_model is None
        self._z_dims = None if world_model is None else (world_model.cfg.rssm.deter, world_model.cfg.stoch_flat)
        super().__init__(policy, dataclasses.replace(cfg.ppo, actor_group="student"), num_envs, device)
        self.policy: StudentPolicy
        self.teachers = teachers.to(self.device)
        self.wm: OnlineWorldModel | ImageFeatures = (
            ImageFeatures(cfg.wm, num_envs, pc.action_dim, self.device) if world_model is None
            else OnlineWorldModel(world_model, cfg.wm, num_envs, cfg.ppo.horizon, self.device,
                                  goal_index=policy.goal_index()))
        # RL only: every env student-driven from the start (rho 0), no teacher-driven episode
        pcg = dataclasses.replace(cfg.pcg, mode="fixed", rho_init=0.0) if cfg.signal == "rl" else cfg.pcg
        self.pcg = PerformanceGuidance(pcg, num_envs, self.device)
        self.c_rl = self.rl_coef(self.iteration)
        self._phi: torch.Tensor | None = None  # phi_t of the pending step
        self._norm_primed = False  # the policy's normaliser got its first statistics (the run's first observation)
        z = lambda: torch.zeros((), device=self.device)  # noqa: E731
        self.ep_return = torch.zeros(num_envs, device=self.device)
        self._sums = {k: z() for k in ("ret_student", "ret_teacher", "n_student", "n_teacher", "r_student",
                                       "r_teacher", "steps_student", "steps_teacher")}

    def rl_coef(self, iteration: int) -> float:
        """c_RL of an iteration: the schedule's (dagger+rl), 0 (dagger) or ``rl_only_coef`` (rl)."""
        c = self.scfg
        return {"dagger+rl": c.rl(iteration), "dagger": 0.0, "rl": c.rl_only_coef}[c.signal]

    def _extra_fields(self) -> dict[str, tuple[int, ...]]:
        fields = {"teacher_mu": (self.policy.action_dim,), "teacher_driven": (), "is_first": ()}
        if self._z_dims is not None:
            deter, stoch = self._z_dims
            fields.update(deter=(deter,), stoch=(stoch,))
        return fields

    # ------------------------------------------------------------------ observations
    @property
    def psi_eligible(self) -> torch.Tensor:
        """[N] bool: student-driven envs, the only ones whose ended episodes update the PSI buffer (6.7)."""
        return self.pcg.psi_eligible

    def student_obs(self, obs: Mapping[str, torch.Tensor], phi: torch.Tensor) -> torch.Tensor:
        """The policy's flat input [N, obs_dim] = [proprio | goal | phi]."""
        w = self.wm.cfg
        return self.policy.pack(_group(obs, w.proprio_group, "StudentDistillation"),
                                _group(obs, w.goal_group, "StudentDistillation"), phi)

    def _teacher_index(self, obs: Mapping[str, torch.Tensor], n: int) -> torch.Tensor:
        name = self.scfg.specialist_group
        if name in obs:
            return obs[name]
        if self.teachers.num_teachers > 1:
            raise KeyError(f"StudentDistillation: {self.teachers.num_teachers} teachers but no {name!r} group naming "
                           "each env's teacher")
        return torch.zeros(n, dtype=torch.long, device=self.device)

    def seed(self, seed: int) -> None:
        """PPO's minibatch generator, the role generator (roles redrawn) and the replay's sampling generator."""
        super().seed(seed)
        self.pcg.seed(seed + 1)
        if self.wm.trainer is not None and self.wm.trainer.replay is not None:
            self.wm.trainer.replay.generator.manual_seed(seed + 2)

    def reset_episodes(self) -> None:
        """Call after an ``env.reset()`` the algorithm did not see: the filter restarts every env."""
        self.wm.reset_episodes()

    # ------------------------------------------------------------------ rollout
    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Filter o_t, act with student and teacher, execute by role; remembers what the update needs."""
        cfg = self.scfg
        first = self.wm.is_first
        phi = self.wm.observe(obs)
        s_obs = self.student_obs(obs, phi)
        if not self._norm_primed:  # afterwards the statistics only change after an update (module docstring)
            self.policy.update_normalizers(s_obs)
            self._norm_primed = True
        out = self.policy.act(s_obs)
        t_obs = _group(obs, cfg.teacher_group, "StudentDistillation")
        t_mu, t_act = self.teachers.act(t_obs, self._teacher_index(obs, t_obs.shape[0]), cfg.teacher_action_clip)
        m = self.pcg.teacher_driven
        actions = torch.where(m[:, None], t_act, out.actions)
        self._phi = phi
        self._pending = {"obs": s_obs, "actions": actions, "log_probs": self.policy.log_prob(out.mu, actions),
                         "mu": out.mu, "values": out.value, "teacher_mu": t_mu, "teacher_driven": m.float(),
                         "is_first": first.float()}
        if not self.direct:
            z = self.wm.latent
            self._pending.update(deter=z.deter, stoch=z.stoch.flatten(-2))
        return actions

    @torch.no_grad()
    def bootstrap_reward(self, reward: torch.Tensor, truncated: torch.Tensor, info: Mapping[str, Any]) -> torch.Tensor:
        """reward + gamma V(terminal obs) where truncated, a select (PPO.bootstrap_reward's rule). The terminal
        observation is sanitised (non-finite -> 0) and its phi comes from a non-committing filter step (or phi_t)."""
        if not self.cfg.bootstrap_truncated:
            return reward
        final = info.get("final_obs")
        if final is None:
            raise KeyError("StudentDistillation: the env's info has no 'final_obs'; it is needed to bootstrap truncations")
        final = {k: _finite(v) for k, v in final.items()}
        if self.scfg.bootstrap_features == "filter":
            a = self.wm.executed(self._pending["actions"])
            phi = self.wm.peek(final, a, torch.zeros_like(truncated, dtype=torch.bool))
        else:
            phi = self._phi
        v = self.policy.value(self.student_obs(final, phi))
        return torch.where(truncated.to(torch.bool), reward + self.cfg.gamma * v.to(reward.dtype), reward)

    @torch.no_grad()
    def process_env_step(self, next_obs: Mapping[str, torch.Tensor], reward: torch.Tensor, terminated: torch.Tensor,
                         truncated: torch.Tensor, info: Mapping[str, Any]) -> None:
        """Store the step started by :meth:`act`; PCG update and role redraw; world-model records."""
        if not self._pending:
            raise RuntimeError("StudentDistillation.process_env_step called without a preceding act()")
        done = terminated | truncated
        r_env = reward.to(torch.float32)
        r = self.bootstrap_reward(r_env, truncated, info)
        self._track(r_env, done)
        self.pcg.observe(r_env)
        self.pcg.redraw(done)
        self.wm.arrive(self._pending["actions"], r_env, terminated, truncated, info.get("final_obs"))
        self.storage.add(**self._pending, rewards=r, dones=done)
        self._pending, self._phi = {}, None

    def _track(self, reward: torch.Tensor, done: torch.Tensor) -> None:
        """Per-role step rewards and returns of ended episodes (device sums, logged by ``update``)."""
        t = self.pcg.teacher_driven.float()
        s, d = self._sums, done.float()
        self.ep_return = self.ep_return + reward
        s["r_teacher"] += (reward * t).sum()
        s["r_student"] += (reward * (1 - t)).sum()
        s["steps_teacher"] += t.sum()
        s["steps_student"] += (1 - t).sum()
        s["ret_teacher"] += (self.ep_return * d * t).sum()
        s["ret_student"] += (self.ep_return * d * (1 - t)).sum()
        s["n_teacher"] += (d * t).sum()
        s["n_student"] += (d * (1 - t)).sum()
        self.ep_return = torch.where(done, torch.zeros_like(self.ep_return), self.ep_return)

    @torch.no_grad()
    def compute_returns(self, last_obs: Mapping[str, torch.Tensor]) -> None:
        """GAE with V(last obs), whose phi is a non-committing filter step (the next ``act`` commits it)."""
        phi = self.wm.peek(last_obs, self.wm.prev_action, self.wm.is_first)
        last_v = self.policy.value(self.student_obs(last_obs, phi))
        self.storage.compute_returns(last_v, self.cfg.gamma, self.cfg.lam)
        if self.cfg.normalize_advantage:
            adv = self.storage["advantages"]
            adv.copy_((adv - adv.mean()) / (adv.std() + 1e-8))

    # ------------------------------------------------------------------ update
    def latent_loss(self, batch: dict[str, torch.Tensor], mu: torch.Tensor) -> torch.Tensor:
        """L_latent of a minibatch over its rows that are not an episode's first (scalar; gradient to ``mu``)."""
        c = self.scfg.latent
        if c.coef == 0.0 or self.direct or self.scfg.signal == "rl":
            return mu.new_zeros(())
        rssm = self.wm.model.rssm
        b = mu.shape[0]
        stoch = batch["stoch"].reshape(b, rssm.cfg.stoch, rssm.cfg.classes)
        start = RSSMState(batch["deter"], stoch, stoch)  # probs are not read by the prior rollout
        valid = batch["is_first"] < 0.5
        target = torch.where(valid[:, None], batch["teacher_mu"], mu.detach())
        loss = latent_distillation_loss(rssm, start, mu, target, c)
        return loss * (b / valid.float().sum().clamp_min(1.0))

    def minibatch_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The student loss of one minibatch and its parts (detached; the PPO parts only when c_RL > 0)."""
        cfg, pcfg, c_rl, pol = self.scfg, self.cfg, self.c_rl, self.policy
        obs = batch["obs"]
        dropout = cfg.imitation_dropout and pol.cfg.dropout > 0.0
        need_ppo = c_rl > 0.0
        imitate = cfg.signal != "rl"  # RL only: no teacher action in the loss
        mu = value = None
        if need_ppo or not dropout or not imitate:
            mu, value = pol.forward_parts(obs)
        if imitate:
            mu_sup = pol.mu(obs, dropout=True) if dropout else mu
            action = ((mu_sup - batch["teacher_mu"]) ** 2).sum(-1).mean()
            latent = self.latent_loss(batch, mu_sup)
            loss = cfg.action_coef * action + latent
        else:
            with torch.no_grad():  # logged only: the student's distance to the teacher
                action = ((mu - batch["teacher_mu"]) ** 2).sum(-1).mean()
            latent = mu.new_zeros(())
            loss = mu.new_zeros(())
        stats = {"action_loss": action, "latent_loss": latent}
        if need_ppo:
            # selects, not products with the role mask: a teacher-driven sample's action may lie far out in the
            # student's tails (sigma 0.055), its ratio overflow to inf, and inf x 0 = NaN (also in the gradient, so
            # the log-ratio itself is selected before the exp)
            student = batch["teacher_driven"] < 0.5
            n_s = student.float().sum().clamp_min(1.0)
            zero = torch.zeros_like(batch["advantages"])
            ratio = torch.exp(torch.where(student, pol.log_prob(mu, batch["actions"]) - batch["log_probs"], zero))
            adv = batch["advantages"]
            surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - pcfg.clip, 1.0 + pcfg.clip))
            actor = torch.where(student, surrogate, zero).sum() / n_s
            critic = ((batch["returns"] - value) ** 2).mean()
            bound = torch.where(student, bound_loss(mu, pcfg.bounds_soft), zero).sum() / n_s
            ppo = actor + pcfg.critic_coef * critic + pcfg.bounds_coef * bound
            loss = loss + c_rl * ppo
            with torch.no_grad():
                dev = torch.where(student, (ratio - 1.0).abs(), zero)
                clip_frac = (dev > pcfg.clip).float().sum() / n_s
                ratio_dev = dev.max()
            stats.update(actor_loss=actor, critic_loss=critic, bounds_loss=bound, ppo_loss=ppo, clip_frac=clip_frac,
                         ratio_dev=ratio_dev)
        stats["loss"] = loss
        return loss, {k: v.detach() for k, v in stats.items()}

    def update(self) -> dict[str, torch.Tensor]:
        """The policy's mini-epochs (c_RL of this iteration), then the world model's due steps; stats for the log."""
        self.c_rl = self.rl_coef(self.iteration)
        st = self.storage
        prop = self.policy.split(st["obs"][: st.step].reshape(-1, self.policy.obs_dim))[0].clone()  # [H N, 1195]
        out = super().update()
        self.policy.normalizer.update(prop)  # the normaliser moves only between iterations (module docstring)
        out.update({f"wm/{k}": v for k, v in self.wm.update().items()})
        self.pcg.set_iteration(self.iteration)  # mode "anneal": rho of the episodes drawn from now on
        out["c_rl"] = torch.tensor(self.c_rl)
        out.update({f"pcg/{k}": v for k, v in self.pcg.stats().items()})
        s = self._sums
        for role in ("student", "teacher"):
            out[f"{role}/reward_step"] = s[f"r_{role}"] / s[f"steps_{role}"].clamp_min(1.0)
            out[f"{role}/episode_return"] = s[f"ret_{role}"] / s[f"n_{role}"].clamp_min(1.0)  # 0 when none ended
            out[f"{role}/episodes"] = s[f"n_{role}"].clone()
        for v in s.values():
            v.zero_()
        return out

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """PPO's (policy with its normaliser, optimiser, minibatch generator, iteration) + PCG, the world model
        (weights with its normalisers, optimiser, schedule, replay, filter state) and the episode bookkeeping."""
        s = super().state_dict()
        s["student"] = {"pcg": self.pcg.state_dict(), "wm": self.wm.state_dict(), "ep_return": self.ep_return.clone(),
                        "sums": {k: v.clone() for k, v in self._sums.items()}, "norm_primed": self._norm_primed}
        return s

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        st = state["student"]
        self.pcg.load_state_dict(st["pcg"])
        self.wm.load_state_dict(st["wm"])
        self.ep_return = st["ep_return"].to(self.device).clone()
        self._norm_primed = bool(st["norm_primed"])
        for k, v in st["sums"].items():
            self._sums[k].copy_(v)
        self.c_rl = self.rl_coef(self.iteration)
