# SPDX-License-Identifier: MIT
"""Structured synthetic step records (wm_batch fields) for world-model tests and benchmarks, until a teacher exists.

A point "object" moves in the world, pushed by the actions; the image shows it as a blob (depth channel darker
where it is, mask channel 1 on the blob), proprio is a fixed random nonlinear function of its state and of the
previous action, and the privileged targets are exact functions of the same state. So the sequences are learnable
(and the object position is observable from images + proprio), unlike noise.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from dreamwarp.learn.rollouts.file import RolloutWriter


def synthetic_sequences(steps: int, num_envs: int, prop_dim: int, action_dim: int,
                        image_shape: tuple[int, int, int] | None = (2, 32, 32), obj_state_dim: int = 13, ig_dim: int = 156,
                        episode_len: int = 40, seed: int = 0, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """Records [T, N, ...] of ``num_envs`` independent envs; episodes of ``episode_len`` steps (staggered), each
    ending in a kept terminal observation."""
    if obj_state_dim != 13:
        raise ValueError(f"synthetic_sequences: obj_state_dim must be 13 (pos, quat, lin vel, ang vel), got {obj_state_dim}")
    g = torch.Generator().manual_seed(seed)
    dt = 1.0 / 30.0
    w_act = torch.randn(action_dim, 3, generator=g) / math.sqrt(action_dim)
    w_prop = torch.randn(6 + action_dim, prop_dim, generator=g) / math.sqrt(6 + action_dim)
    w_ig = torch.randn(6, ig_dim, generator=g) / math.sqrt(6)
    origin = torch.tensor([2.0, -1.0, 0.6])  # far from the world origin on purpose (normalisation must cope)
    phase = torch.randint(0, episode_len, (num_envs,), generator=g)

    pos = origin + 0.3 * torch.randn(num_envs, 3, generator=g)
    vel = torch.zeros(num_envs, 3)
    yaw = torch.zeros(num_envs)
    action = torch.zeros(num_envs, action_dim)
    reward = torch.zeros(num_envs)
    out: dict[str, list[torch.Tensor]] = {k: [] for k in ("prop", "image", "prev_action", "reward", "is_first",
                                                        "is_terminal", "obj_state", "ig", "obj_contact")}
    for t in range(steps):
        k = (t + phase) % episode_len
        is_first = k == 0
        is_terminal = k == episode_len - 1
        if t == 0:
            is_first = torch.ones(num_envs, dtype=torch.bool)
        if bool(is_first.any()):
            m = is_first[:, None]
            pos = torch.where(m, origin + 0.3 * torch.randn(num_envs, 3, generator=g), pos)
            vel = torch.where(m, torch.zeros_like(vel), vel)
            yaw = torch.where(is_first, torch.zeros_like(yaw), yaw)
        prev_action = torch.where(is_first[:, None], torch.zeros_like(action), action)
        rew = torch.where(is_first, torch.zeros_like(reward), reward)
        yaw_rate = vel[:, 0] - vel[:, 1]
        quat = torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), torch.sin(yaw / 2), torch.cos(yaw / 2)], -1)
        ang = torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), yaw_rate], -1)
        state6 = torch.cat([pos - origin, vel], -1)
        out["prop"].append(torch.tanh(torch.cat([state6, prev_action], -1) @ w_prop))
        out["prev_action"].append(prev_action)
        out["reward"].append(rew)
        out["is_first"].append(is_first.clone())
        out["is_terminal"].append(is_terminal.clone())
        out["obj_state"].append(torch.cat([pos, quat, vel, ang], -1))
        out["ig"].append(state6 @ w_ig)
        out["obj_contact"].append((pos[:, 2] > origin[2]).float())
        if image_shape is not None:
            out["image"].append(_render(pos - origin, image_shape))
        # dynamics: the action pushes the object; reward = closeness to the origin point
        action = torch.tanh(torch.randn(num_envs, action_dim, generator=g))
        vel = 0.9 * vel + 0.5 * (action @ w_act)
        pos = pos + dt * 3.0 * vel
        yaw = yaw + dt * yaw_rate
        reward = torch.exp(-(pos - origin).norm(dim=-1))
    data = {k: torch.stack(v).to(device) for k, v in out.items() if v}
    return data


def _render(rel: torch.Tensor, image_shape: tuple[int, int, int]) -> torch.Tensor:
    """[N, 3] position relative to the scene centre -> [N, C, H, W] float images in [0, 1]: depth, mask (, zeros)."""
    C, H, W = image_shape
    n = rel.shape[0]
    ys = torch.linspace(-1, 1, H).view(1, H, 1)
    xs = torch.linspace(-1, 1, W).view(1, 1, W)
    cx = torch.tanh(rel[:, 0]).view(n, 1, 1)
    cy = torch.tanh(rel[:, 1]).view(n, 1, 1)
    blob = torch.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * 0.15**2))  # [N, H, W]
    near = (0.4 + 0.2 * torch.tanh(rel[:, 2])).view(n, 1, 1)
    depth = 1.0 - (1.0 - near) * blob
    mask = (blob > 0.5).float()
    chans = [depth, mask] + [torch.zeros_like(depth)] * (C - 2)
    return torch.stack(chans[:C], 1).clamp(0, 1)


def write_synthetic_rollouts(directory: str | Path, steps: int, num_envs: int, prop_dim: int, action_dim: int,
                             image_shape: tuple[int, int, int] | None = (2, 32, 32), ig_dim: int = 156, seed: int = 0,
                             chunk_steps: int = 64, episode_len: int = 40) -> Path:
    """Synthetic sequences written as a rollout directory (for testing ``train-wm`` / ``eval-wm``)."""
    data = synthetic_sequences(steps, num_envs, prop_dim, action_dim, image_shape, ig_dim=ig_dim, seed=seed,
                               episode_len=episode_len)
    with RolloutWriter(directory, num_envs, prop_dim, action_dim, image_shape, ig_dim=ig_dim, chunk_steps=chunk_steps,
                       meta={"source": "dreamwarp.learn.rollouts.synthetic", "seed": seed}, overwrite=True) as w:
        for t in range(steps):
            w.append(**{k: v[t] for k, v in data.items()})
    return Path(directory)
