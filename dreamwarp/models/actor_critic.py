# SPDX-License-Identifier: MIT
"""Separate actor and critic MLPs with a fixed Gaussian std (docs/training.md#actor-critic; InterMimic's ``intermimic``
network builder with ``separate: True``).

Actor: normalised obs -> MLP [1024, 1024, 512] ReLU -> linear mu (action dim).
Critic: its own MLP of the same size -> 1. log-std is fixed at -2.9 (sigma ~ 0.055), not learned.
The running observation normalisers are submodules, so a checkpoint carries them; by default the
critic reads the actor's (normalised) observation, an optional separate critic group gets its own
normaliser.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from dreamwarp.models.normalization import ObservationNormalizer

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_ACTIVATIONS = {"relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU, "tanh": nn.Tanh}


@dataclass(frozen=True)
class ActorCriticConfig:
    """Network sizes and the action distribution; defaults = the InterMimic teacher."""

    actor_hidden: tuple[int, ...] = (1024, 1024, 512)  # D.7 intermimic builder
    critic_hidden: tuple[int, ...] = (1024, 1024, 512)  # separate critic of the same size
    activation: str = "relu"
    init_log_std: float = -2.9  # D.7 fixed log-std (sigma ~ 0.055)
    learn_log_std: bool = False  # D.7: not learned
    normalize_obs: bool = True  # normalize_input: True
    obs_clip: float = 5.0  # rl_games RunningMeanStd clamp +-5
    norm_eps: float = 1e-5
    # scale of the actor's last layer at initialisation; 1.0 = PyTorch's default (as the reference
    # code). A small value (0.01, Andrychowicz et al. 2021, "What matters in on-policy RL") starts
    # the policy at actions ~ 0, i.e. at the PD hold of the zero pose, instead of random targets
    actor_output_gain: float = 1.0

    def __post_init__(self) -> None:
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {self.activation!r}")


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, activation: str) -> nn.Sequential:
    """Linear/activation stack ending in a plain linear layer."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), _ACTIVATIONS[activation]()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class ActOutput(NamedTuple):
    actions: torch.Tensor  # [N, A] sampled (not clamped)
    log_prob: torch.Tensor  # [N]
    mu: torch.Tensor  # [N, A]
    value: torch.Tensor  # [N]


class ActorCritic(nn.Module):
    """Gaussian policy with a separate value network; obs are raw, normalisation happens inside."""

    def __init__(
        self, obs_dim: int, action_dim: int, cfg: ActorCriticConfig = ActorCriticConfig(), critic_obs_dim: int | None = None
    ) -> None:
        super().__init__()
        self.cfg, self.obs_dim, self.action_dim = cfg, obs_dim, action_dim
        self.critic_obs_dim = critic_obs_dim
        self.actor_normalizer = ObservationNormalizer(obs_dim, cfg.norm_eps, cfg.obs_clip) if cfg.normalize_obs else None
        self.critic_normalizer = (
            ObservationNormalizer(critic_obs_dim, cfg.norm_eps, cfg.obs_clip)
            if cfg.normalize_obs and critic_obs_dim is not None
            else None
        )
        self.actor = mlp(obs_dim, cfg.actor_hidden, action_dim, cfg.activation)
        if cfg.actor_output_gain != 1.0:
            with torch.no_grad():
                self.actor[-1].weight.mul_(cfg.actor_output_gain)
                self.actor[-1].bias.mul_(cfg.actor_output_gain)
        self.critic = mlp(critic_obs_dim or obs_dim, cfg.critic_hidden, 1, cfg.activation)
        log_std = torch.full((action_dim,), cfg.init_log_std)
        if cfg.learn_log_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)

    # ------------------------------------------------------------------ pieces
    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor_normalizer(obs) if self.actor_normalizer is not None else obs

    def normalize_critic(self, critic_obs: torch.Tensor | None, actor_obs: torch.Tensor) -> torch.Tensor:
        if self.critic_obs_dim is None:
            return self.normalize(actor_obs)
        if critic_obs is None:
            raise ValueError("this ActorCritic has a separate critic observation; pass critic_obs")
        return self.critic_normalizer(critic_obs) if self.critic_normalizer is not None else critic_obs

    def update_normalizers(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None) -> None:
        """Merge a batch of raw observations into the running statistics."""
        if self.actor_normalizer is not None:
            self.actor_normalizer.update(obs)
        if self.critic_normalizer is not None and critic_obs is not None:
            self.critic_normalizer.update(critic_obs)

    def mu(self, obs: torch.Tensor) -> torch.Tensor:
        """Action mean [N, A] from raw obs [N, D]."""
        return self.actor(self.normalize(obs))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The module's call is the deterministic action: mu [N, A]."""
        return self.mu(obs)

    def value(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None) -> torch.Tensor:
        """State value [N] from raw obs."""
        return self.critic(self.normalize_critic(critic_obs, obs)).squeeze(-1)

    @property
    def std(self) -> torch.Tensor:
        return self.log_std.exp()

    def log_prob(self, mu: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Diagonal-Gaussian log density summed over action dims -> [N]."""
        # written out: torch.distributions.Normal validates its arguments, a host sync per call on a GPU
        std = self.std.expand_as(mu)
        return (-((actions - mu) ** 2) / (2.0 * std**2) - std.log() - _HALF_LOG_2PI).sum(-1)

    def entropy(self, mu: torch.Tensor) -> torch.Tensor:
        return (0.5 + _HALF_LOG_2PI + self.std.expand_as(mu).log()).sum(-1)

    # ------------------------------------------------------------------ rollout / update
    def act(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None, deterministic: bool = False) -> ActOutput:
        """Sample actions (global torch RNG) for raw obs [N, D]."""
        mu = self.mu(obs)
        actions = mu if deterministic else mu + self.std * torch.randn_like(mu)
        return ActOutput(actions, self.log_prob(mu, actions), mu, self.value(obs, critic_obs))

    def evaluate(
        self, obs: torch.Tensor, actions: torch.Tensor, critic_obs: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log_prob [N], value [N], mu [N, A], entropy [N]) of given actions."""
        mu = self.mu(obs)
        return self.log_prob(mu, actions), self.value(obs, critic_obs), mu, self.entropy(mu)
