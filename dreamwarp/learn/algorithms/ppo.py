# SPDX-License-Identifier: MIT
"""PPO as InterMimic trains its teachers (rl_games-derived; docs/training.md#ppo).

Loss per minibatch: L = L_actor + critic_coef * L_critic + bounds_coef * L_bound - entropy_coef * H
with the clipped surrogate (clip 0.2), an unclipped squared value error (clip_value false), and a
soft action bound sum((max(mu - 1, 0))^2 + (min(mu + 1, 0))^2). Advantages are normalised over the
whole batch. No gradient clipping (truncate_grads false). Timeouts are bootstrapped: for truncated
envs gamma * V(final observation) is added to the reward (rsl_rl style; rl_games multiplies the
next value by 1 - terminated, the same thing); terminated envs are not bootstrapped. Both the
bootstrap and GAE select with ``torch.where`` rather than multiplying by a 0/1 mask, so a non-finite
terminal observation of an ended env cannot turn the batch into NaN (NaN x 0 = NaN).

The algorithm reads its observations from the env's observation dict by group name
(``PPOConfig.actor_group``, the teacher reads "teacher"; ``critic_group`` None = same as actor).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

from dreamwarp.distributed import all_reduce_gradients
from dreamwarp.learn.algorithms.rollout_storage import RolloutStorage
from dreamwarp.models.actor_critic import ActorCritic


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters; defaults = InterMimic teacher ``train/rlg/omomo.yaml``."""

    horizon: int = 32  # horizon_length (student omomo_all: 16)
    minibatch_size: int = 16384  # minibatch_size (student: 8192)
    mini_epochs: int = 6  # mini_epochs
    learning_rate: float = 2e-5  # constant schedule, Adam
    adam_eps: float = 1e-8  # common_agent: optim.Adam(eps=1e-08)
    weight_decay: float = 0.0
    gamma: float = 0.99
    lam: float = 0.95  # tau
    clip: float = 0.2  # e_clip
    critic_coef: float = 5.0
    clip_value: bool = False  # clip_value: false
    bounds_coef: float = 10.0  # bounds_loss_coef
    bounds_soft: float = 1.0  # common_agent.bound_loss soft_bound
    entropy_coef: float = 0.0  # entropy term commented out
    normalize_advantage: bool = True
    max_grad_norm: float | None = None  # truncate_grads: false (grad_norm 1.0 unused)
    bootstrap_truncated: bool = True
    actor_group: str = "teacher"  # observation group the actor (and by default the critic) reads
    critic_group: str | None = None  # None = the actor's group
    # update levers (docs/training.md#ppo), off by default: the defaults are the reference's numbers exactly.
    # fused_optimizer: torch.optim.Adam(fused=True), one kernel for every parameter's step where the device has the
    # fused kernel (CUDA; CPU since torch 2.4), else the default implementation; equal to it up to float rounding
    fused_optimizer: bool = False
    # autocast_bf16: the update's network forward in bfloat16 autocast (hidden layers; the output layers, the
    # normaliser and the loss stay float32, see PPO.evaluate_batch); measured tolerance in tests/learn/test_ppo_levers.py
    autocast_bf16: bool = False

    @classmethod
    def student(cls, **overrides: Any) -> PPOConfig:
        """InterMimic student ``omomo_all.yaml``: horizon 16, minibatch 8192."""
        return cls(**{"horizon": 16, "minibatch_size": 8192, "actor_group": "student", **overrides})


def bound_loss(mu: torch.Tensor, soft: float = 1.0) -> torch.Tensor:
    """Squared excess of |mu| over ``soft``, summed over action dims -> [B]."""
    return ((mu - soft).clamp_min(0.0) ** 2 + (mu + soft).clamp_max(0.0) ** 2).sum(-1)


class PPO:
    """On-policy algorithm: ``act`` -> env step -> ``process_env_step`` (x horizon) -> ``compute_returns`` -> ``update``."""

    def __init__(self, policy: ActorCritic, cfg: PPOConfig, num_envs: int, device: str | torch.device = "cpu") -> None:
        self.policy, self.cfg, self.device = policy.to(device), cfg, torch.device(device)
        self.optimizer = make_adam(self.policy.parameters(), cfg, self.device)
        if cfg.autocast_bf16 and not _autocast_ready(self.policy):
            raise ValueError(f"PPOConfig.autocast_bf16 needs an ActorCritic whose actor and critic are nn.Sequential MLPs "
                             f"ending in nn.Linear, got {type(self.policy).__name__}")
        self.storage = RolloutStorage(
            num_envs, cfg.horizon, policy.obs_dim, policy.action_dim, self.device,
            critic_obs_dim=policy.critic_obs_dim, extra=self._extra_fields(),
        )
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(0)
        self.iteration = 0
        self._pending: dict[str, torch.Tensor] = {}

    @property
    def horizon(self) -> int:
        return self.cfg.horizon

    # ------------------------------------------------------------------ hooks for subclasses
    def _extra_fields(self) -> dict[str, tuple[int, ...]]:
        return {}

    def seed(self, seed: int) -> None:
        self.generator.manual_seed(seed)

    # ------------------------------------------------------------------ observations
    def actor_obs(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return _group(obs, self.cfg.actor_group)

    def critic_obs(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor | None:
        return None if self.cfg.critic_group is None else _group(obs, self.cfg.critic_group)

    # ------------------------------------------------------------------ rollout
    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Sample actions for the current observations and remember what the update needs."""
        a_obs, c_obs = self.actor_obs(obs), self.critic_obs(obs)
        self.policy.update_normalizers(a_obs, c_obs)
        out = self.policy.act(a_obs, c_obs)
        self._pending = {"obs": a_obs, "actions": out.actions, "log_probs": out.log_prob, "mu": out.mu, "values": out.value}
        if c_obs is not None:
            self._pending["critic_obs"] = c_obs
        return out.actions

    @torch.no_grad()
    def bootstrap_reward(
        self, reward: torch.Tensor, truncated: torch.Tensor, info: Mapping[str, Any]
    ) -> torch.Tensor:
        """reward + gamma * V(final obs) where truncated (the env's terminal observation in info['final_obs']).

        A select, not a product: the terminal observation of a failed (terminated) env may hold
        non-finite values, and ``gamma * V * 0`` would still be NaN and poison the whole batch through
        the advantage normalisation. Final observations are also sanitised (non-finite -> 0) before
        the critic sees them.
        """
        if not self.cfg.bootstrap_truncated:
            return reward
        final = info.get("final_obs")
        if final is None:
            raise KeyError("PPO: the env's info has no 'final_obs'; it is needed to bootstrap truncated episodes")
        a_final = self.actor_obs(final)
        if a_final.shape[0] != reward.shape[0]:
            raise ValueError(
                f"info['final_obs'][{self.cfg.actor_group!r}] has {a_final.shape[0]} rows for {reward.shape[0]} envs; "
                "it must be full-size [N, D] (rows of ended envs hold their terminal observation)"
            )
        c_final = self.critic_obs(final)
        v = self.policy.value(_finite(a_final), None if c_final is None else _finite(c_final))
        return torch.where(truncated.to(torch.bool), reward + self.cfg.gamma * v.to(reward.dtype), reward)

    @torch.no_grad()
    def process_env_step(
        self,
        next_obs: Mapping[str, torch.Tensor],
        reward: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        info: Mapping[str, Any],
    ) -> None:
        """Store the transition started by the last :meth:`act`."""
        if not self._pending:
            raise RuntimeError("PPO.process_env_step called without a preceding act()")
        r = self.bootstrap_reward(reward.to(torch.float32), truncated, info)
        self.storage.add(**self._pending, rewards=r, dones=terminated | truncated)
        self._pending = {}

    @torch.no_grad()
    def compute_returns(self, last_obs: Mapping[str, torch.Tensor]) -> None:
        last_v = self.policy.value(self.actor_obs(last_obs), self.critic_obs(last_obs))
        self.storage.compute_returns(last_v, self.cfg.gamma, self.cfg.lam)
        if self.cfg.normalize_advantage:
            adv = self.storage["advantages"]
            adv.copy_((adv - adv.mean()) / (adv.std() + 1e-8))

    # ------------------------------------------------------------------ update
    def minibatch_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """PPO loss of one minibatch and its parts (detached)."""
        cfg = self.cfg
        log_prob, value, mu, entropy = self.evaluate_batch(batch["obs"], batch["actions"], batch.get("critic_obs"))
        ratio = torch.exp(log_prob - batch["log_probs"])
        adv = batch["advantages"]
        actor = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip)).mean()
        if cfg.clip_value:
            v_clip = batch["values"] + (value - batch["values"]).clamp(-cfg.clip, cfg.clip)
            critic = torch.max((value - batch["returns"]) ** 2, (v_clip - batch["returns"]) ** 2).mean()
        else:
            critic = ((batch["returns"] - value) ** 2).mean()
        bound = bound_loss(mu, cfg.bounds_soft).mean()
        ent = entropy.mean()
        loss = actor + cfg.critic_coef * critic + cfg.bounds_coef * bound - cfg.entropy_coef * ent
        with torch.no_grad():
            clip_frac = ((ratio - 1.0).abs() > cfg.clip).float().mean()
            kl = _gaussian_kl(batch["mu"], mu, self.policy.std)
        stats = {"actor_loss": actor, "critic_loss": critic, "bounds_loss": bound, "entropy": ent,
                 "clip_frac": clip_frac, "kl": kl}
        return loss, {k: v.detach() for k, v in stats.items()}

    def evaluate_batch(self, obs: torch.Tensor, actions: torch.Tensor, critic_obs: torch.Tensor | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log_prob [B], value [B], mu [B, A], entropy [B]) of the update's forward: ``ActorCritic.evaluate``, or with
        ``autocast_bf16`` the same with the hidden layers in bfloat16 autocast. The output layers run in float32 on the
        float32 cast of the last hidden features: with sigma ~ 0.055 a bfloat16 mu (8 significant bits) would move
        log-probabilities summed over 153 actions by O(1), so the PPO ratio would be noise."""
        if not self.cfg.autocast_bf16:
            return self.policy.evaluate(obs, actions, critic_obs)
        p = self.policy
        x_a = p.normalize(obs)
        x_c = p.normalize_critic(critic_obs, obs)
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16):
            h_a, h_c = p.actor[:-1](x_a), p.critic[:-1](x_c)
        mu = p.actor[-1](h_a.float())
        value = p.critic[-1](h_c.float()).squeeze(-1)
        return p.log_prob(mu, actions), value, mu, p.entropy(mu)

    def update(self) -> dict[str, torch.Tensor]:
        """Mini-epochs over the stored batch; returns mean statistics (device scalars)."""
        sums: dict[str, torch.Tensor] = {}
        count = 0
        for batch in self.storage.minibatches(self.cfg.minibatch_size, self.cfg.mini_epochs, self.generator):
            loss, stats = self.minibatch_loss(batch)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            all_reduce_gradients(self.policy.parameters())  # torchrun: average over ranks (no-op otherwise)
            if self.cfg.max_grad_norm is not None:
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.cfg.max_grad_norm)
            self.optimizer.step()
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
            count += 1
        self.storage.clear()
        self.iteration += 1
        out = {k: v / count for k, v in sums.items()}
        out["learning_rate"] = torch.full((), float(self.optimizer.param_groups[0]["lr"]), device=self.device)  # no host-to-device copy
        return out

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        return {
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "iteration": self.iteration,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.iteration = int(state["iteration"])

    def train_mode(self) -> None:
        self.policy.train()

    def eval_mode(self) -> None:
        self.policy.eval()


def fused_adam_supported(device: str | torch.device) -> bool:
    """Whether torch has the fused Adam kernel for ``device``'s type."""
    try:
        from torch.optim.optimizer import _get_fused_kernels_supported_devices
    except ImportError:  # pragma: no cover - older torch: CUDA only
        return torch.device(device).type == "cuda"
    return torch.device(device).type in _get_fused_kernels_supported_devices()


def make_adam(params: Any, cfg: PPOConfig, device: str | torch.device) -> torch.optim.Adam:
    """The update's Adam (lr, eps, weight decay of ``cfg``), fused where ``cfg.fused_optimizer`` asks and ``device``
    supports it (else the default implementation)."""
    fused = cfg.fused_optimizer and fused_adam_supported(device)
    return torch.optim.Adam(params, lr=cfg.learning_rate, eps=cfg.adam_eps, weight_decay=cfg.weight_decay,
                            **({"fused": True} if fused else {}))


def _autocast_ready(policy: Any) -> bool:
    nets = [getattr(policy, "actor", None), getattr(policy, "critic", None)]
    return all(isinstance(n, torch.nn.Sequential) and isinstance(n[-1], torch.nn.Linear) for n in nets)


def _finite(x: torch.Tensor) -> torch.Tensor:
    """x with NaN and +-Inf replaced by 0 (terminal observations only feed a value that a select may drop)."""
    return torch.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)


def _group(obs: Mapping[str, torch.Tensor], name: str) -> torch.Tensor:
    if name not in obs:
        raise KeyError(f"observation group {name!r} not in the env's observations (groups: {sorted(obs)})")
    return obs[name]


def _gaussian_kl(mu_old: torch.Tensor, mu_new: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Mean KL(old || new) for equal fixed std: sum((mu_old - mu_new)^2 / (2 std^2))."""
    return (((mu_old - mu_new) ** 2) / (2.0 * std**2)).sum(-1).mean()
