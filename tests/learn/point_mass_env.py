# SPDX-License-Identifier: MIT
"""A pure-torch vectorised point-mass reaching task for the learner tests (not part of the package).

N point masses in the plane chase a target: the goal for specialist 0, the mirrored goal for
specialist 1. Observation groups: "teacher" [pos, vel, goal] (6), "student" = teacher + one-hot
specialist, "specialist" [N] long. Reward exp(-|pos - target|^2) per step; leaving |pos| < 3 is a
failure (terminated), 64 steps a timeout (truncated). Every step draws the same random numbers
whatever ends, so runs are reproducible; ``state_dict`` captures everything including the RNG.
"""

from __future__ import annotations

import torch


class PointMassEnv:
    def __init__(self, num_envs: int = 64, device: str = "cpu", seed: int = 0, episode_length: int = 64, num_specialists: int = 1):
        self.num_envs, self.device = num_envs, torch.device(device)
        self.episode_length, self.num_specialists = episode_length, num_specialists
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        n = num_envs
        self.pos = torch.zeros(n, 2, device=self.device)
        self.vel = torch.zeros(n, 2, device=self.device)
        self.goal = torch.zeros(n, 2, device=self.device)
        self.t = torch.zeros(n, dtype=torch.long, device=self.device)
        self.specialist = torch.arange(n, device=self.device) % num_specialists

    def _draw(self) -> tuple[torch.Tensor, torch.Tensor]:
        u = torch.rand(self.num_envs, 4, generator=self.gen, device=self.device) * 2 - 1
        return u[:, :2] * 1.5, u[:, 2:]

    def target(self) -> torch.Tensor:
        return torch.where((self.specialist == 1)[:, None], -self.goal, self.goal)

    def observations(self) -> dict[str, torch.Tensor]:
        teacher = torch.cat([self.pos, self.vel, self.goal], -1)
        onehot = torch.nn.functional.one_hot(self.specialist, self.num_specialists).float()
        return {"teacher": teacher, "student": torch.cat([teacher, onehot], -1), "specialist": self.specialist}

    def reset(self) -> dict[str, torch.Tensor]:
        self.pos, self.goal = self._draw()
        self.vel.zero_()
        # staggered episode clocks so episodes end at different steps
        self.t = torch.randint(0, self.episode_length, (self.num_envs,), generator=self.gen, device=self.device)
        return self.observations()

    def step(self, actions: torch.Tensor):
        a = actions.clamp(-1.0, 1.0)
        self.vel = 0.8 * self.vel + 0.3 * a
        self.pos = self.pos + 0.1 * self.vel
        self.t += 1
        d2 = ((self.pos - self.target()) ** 2).sum(-1)
        reward = torch.exp(-d2)
        terminated = self.pos.abs().amax(-1) > 3.0
        truncated = (self.t >= self.episode_length) & ~terminated
        final = self.observations()
        done = terminated | truncated
        new_pos, new_goal = self._draw()
        self.pos = torch.where(done[:, None], new_pos, self.pos)
        self.goal = torch.where(done[:, None], new_goal, self.goal)
        self.vel = torch.where(done[:, None], torch.zeros_like(self.vel), self.vel)
        self.t = torch.where(done, torch.zeros_like(self.t), self.t)
        info = {"final_obs": final, "reward_terms": {"distance": d2.sqrt()}}
        return self.observations(), reward, terminated, truncated, info

    def state_dict(self) -> dict:
        return {"pos": self.pos.clone(), "vel": self.vel.clone(), "goal": self.goal.clone(), "t": self.t.clone(),
                "gen": self.gen.get_state()}

    def load_state_dict(self, s: dict) -> None:
        self.pos, self.vel, self.goal, self.t = s["pos"].clone(), s["vel"].clone(), s["goal"].clone(), s["t"].clone()
        self.gen.set_state(s["gen"])
