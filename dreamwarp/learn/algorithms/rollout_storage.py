# SPDX-License-Identifier: MIT
"""On-device rollout buffer of one PPO iteration and GAE (docs/training.md#ppo: gamma 0.99, lambda 0.95).

Tensors are [H, N, ...] (horizon x envs). ``dones`` marks steps after which the episode ended
(terminated or truncated); truncations are bootstrapped by the caller, which adds
gamma * V(final observation) to that step's reward before storing it (rsl_rl style), so GAE here
only needs the done mask. Extra per-step fields (e.g. a teacher's action mean for distillation)
are declared at construction.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch


class RolloutStorage:
    """Fixed-size buffer; fill with :meth:`add` H times, then :meth:`compute_returns`, then :meth:`minibatches`."""

    def __init__(
        self,
        num_envs: int,
        horizon: int,
        obs_dim: int,
        action_dim: int,
        device: str | torch.device = "cpu",
        critic_obs_dim: int | None = None,
        extra: dict[str, tuple[int, ...]] | None = None,
    ) -> None:
        self.num_envs, self.horizon, self.device = num_envs, horizon, torch.device(device)
        h, n = horizon, num_envs

        def z(*tail: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros((h, n) + tail, device=self.device, dtype=dtype)

        self.data: dict[str, torch.Tensor] = {
            "obs": z(obs_dim),
            "actions": z(action_dim),
            "log_probs": z(),
            "mu": z(action_dim),
            "values": z(),
            "rewards": z(),
            "dones": z(dtype=torch.bool),
            "returns": z(),
            "advantages": z(),
        }
        if critic_obs_dim is not None:
            self.data["critic_obs"] = z(critic_obs_dim)
        for name, tail in (extra or {}).items():
            if name in self.data:
                raise ValueError(f"RolloutStorage: extra field {name!r} clashes with a built-in field")
            self.data[name] = z(*tail)
        self.step = 0

    def __getitem__(self, name: str) -> torch.Tensor:
        return self.data[name]

    def add(self, **fields: torch.Tensor) -> None:
        """Store one step; every given field is copied into row ``self.step``."""
        if self.step >= self.horizon:
            raise RuntimeError(f"RolloutStorage is full ({self.horizon} steps); call clear() after the update")
        for name, value in fields.items():
            if name not in self.data:
                raise KeyError(f"RolloutStorage has no field {name!r}; fields: {sorted(self.data)}")
            self.data[name][self.step].copy_(value)
        self.step += 1

    def clear(self) -> None:
        self.step = 0

    @torch.no_grad()
    def compute_returns(self, last_values: torch.Tensor, gamma: float, lam: float) -> None:
        """GAE: delta_t = r_t + gamma V_{t+1} (1 - d_t) - V_t, A_t = delta_t + gamma lam (1 - d_t) A_{t+1}."""
        if self.step != self.horizon:
            raise RuntimeError(f"compute_returns needs a full buffer, have {self.step}/{self.horizon} steps")
        values, rewards, dones = self.data["values"], self.data["rewards"], self.data["dones"]
        adv = torch.zeros_like(last_values)
        zero = torch.zeros_like(last_values)
        for t in reversed(range(self.horizon)):
            next_v = last_values if t == self.horizon - 1 else values[t + 1]
            # selects, not products with (1 - d_t): a non-finite value past an episode end must not leak in
            delta = rewards[t] + torch.where(dones[t], zero, gamma * next_v) - values[t]
            adv = delta + torch.where(dones[t], zero, gamma * lam * adv)
            self.data["advantages"][t] = adv
        self.data["returns"].copy_(self.data["advantages"] + values)

    def minibatches(self, minibatch_size: int, epochs: int, generator: torch.Generator | None = None) -> Iterator[dict[str, torch.Tensor]]:
        """Shuffled minibatches of flattened [H * N] samples, ``epochs`` passes over the batch."""
        total = self.horizon * self.num_envs
        if minibatch_size > total or total % minibatch_size != 0:
            raise ValueError(
                f"minibatch_size {minibatch_size} must divide the batch of {self.horizon} x {self.num_envs} = {total} samples"
            )
        flat = {k: v.reshape((total,) + v.shape[2:]) for k, v in self.data.items()}
        for _ in range(epochs):
            perm = torch.randperm(total, device=self.device, generator=generator)
            for start in range(0, total, minibatch_size):
                idx = perm[start : start + minibatch_size]
                yield {k: v[idx] for k, v in flat.items()}
