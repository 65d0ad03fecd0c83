# SPDX-License-Identifier: MIT
"""A pure-torch vectorised stand-in for HoiEnv's student groups, for the student-learner tests (not in the package).

N point masses chase a goal in the plane (as point_mass_env.py). Groups, sized for the ``tiny`` world-model preset
(prop 12, 4 actions, 16 x 16 images, IG 6):

* ``proprio`` [N, 8] = [pos 2, vel 2, tanh(pos) 2, tanh(vel) 2]; ``goal`` [N, 4] = two "horizons" [goal 2, goal - pos 2];
* ``image`` [N, 2, 16, 16]: depth (1 - 0.5 blob at pos) and a mask of the blob, in [0, 1];
* ``privileged`` [N, 20] = [obj_state 13 (pos, 0, identity quat, vel, 0, zeros 3), IG 6, contact 1]: WM targets only;
* ``teacher`` [N, 8] = [pos, vel, goal, obj offset 2] (the last 2 values are privileged-only: a hidden offset);
* ``specialist`` [N] long (0, or alternating 0/1 with two teachers).

Actions [N, 4]: the first two push the mass (vel <- 0.8 vel + 0.3 a), the last two do nothing. Reward
exp(-|pos - goal|^2); |pos| > 3 fails (terminated), ``episode_length`` steps time out (truncated), clocks staggered.
``teacher_weights`` gives a linear controller on the teacher obs that a student can reproduce from proprio + goal.
Every step draws the same random numbers whatever ends; ``state_dict`` captures everything including the RNG.
"""

from __future__ import annotations

import torch

from dreamwarp.models.actor_critic import ActorCritic, ActorCriticConfig

LINEAR = ActorCriticConfig(actor_hidden=(), critic_hidden=(4,))
TEACHER_DIM, PROPRIO_DIM, GOAL_DIM, ACTION_DIM, IG_DIM = 8, 8, 4, 4, 6
PRIVILEGED_DIM = 13 + IG_DIM + 1


class StudentFakeEnv:
    def __init__(self, num_envs: int = 16, device: str = "cpu", seed: int = 0, episode_length: int = 24,
                 num_specialists: int = 1, image_size: int = 16) -> None:
        self.num_envs, self.device = num_envs, torch.device(device)
        self.episode_length, self.num_specialists, self.image_size = episode_length, num_specialists, image_size
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        n = num_envs
        self.pos = torch.zeros(n, 2, device=self.device)
        self.vel = torch.zeros(n, 2, device=self.device)
        self.goal = torch.zeros(n, 2, device=self.device)
        self.offset = torch.zeros(n, 2, device=self.device)  # privileged-only "object" offset
        self.t = torch.zeros(n, dtype=torch.long, device=self.device)
        self.specialist = torch.arange(n, device=self.device) % num_specialists
        g = torch.linspace(-3.0, 3.0, image_size, device=self.device)
        self.grid = torch.stack(torch.meshgrid(g, g, indexing="ij"), dim=-1)  # [H, W, 2]
        self.quat = torch.zeros(n, 4, device=self.device)
        self.quat[:, 3].fill_(1.0)  # identity (xyzw)

    def _draw(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        u = torch.rand(self.num_envs, 6, generator=self.gen, device=self.device) * 2 - 1
        return u[:, :2] * 1.5, u[:, 2:4], u[:, 4:]

    def observations(self) -> dict[str, torch.Tensor]:
        n = self.num_envs
        blob = torch.exp(-((self.grid[None] - self.pos[:, None, None]) ** 2).sum(-1) / 0.3)  # [N, H, W]
        image = torch.stack([1.0 - 0.5 * blob, (blob > 0.5).float()], dim=1)
        quat = self.quat
        zeros = torch.zeros(n, 1, device=self.device)
        obj_pos = self.pos + self.offset
        obj_state = torch.cat([obj_pos, zeros, quat, self.vel, zeros, torch.zeros(n, 3, device=self.device)], -1)
        ig = torch.cat([self.goal - obj_pos, self.offset, self.vel], -1)
        contact = ((self.pos - self.goal).norm(dim=-1, keepdim=True) < 0.3).float()
        return {
            "proprio": torch.cat([self.pos, self.vel, torch.tanh(self.pos), torch.tanh(self.vel)], -1),
            "goal": torch.cat([self.goal, self.goal - self.pos], -1),
            "image": image,
            "privileged": torch.cat([obj_state, ig, contact], -1),
            "teacher": torch.cat([self.pos, self.vel, self.goal, self.offset], -1),
            "specialist": self.specialist.clone(),
        }

    def reset(self) -> dict[str, torch.Tensor]:
        self.pos, self.goal, self.offset = self._draw()
        self.vel.zero_()
        self.t = torch.randint(0, self.episode_length, (self.num_envs,), generator=self.gen, device=self.device)
        return self.observations()

    def step(self, actions: torch.Tensor):
        a = actions.clamp(-1.0, 1.0)
        self.vel = 0.8 * self.vel + 0.3 * a[:, :2]
        self.pos = self.pos + 0.1 * self.vel
        self.t = self.t + 1
        reward = torch.exp(-((self.pos - self.goal) ** 2).sum(-1))
        terminated = self.pos.abs().amax(-1) > 3.0
        truncated = (self.t >= self.episode_length) & ~terminated
        final = self.observations()
        done = terminated | truncated
        pos, goal, offset = self._draw()
        d = done[:, None]
        self.pos = torch.where(d, pos, self.pos)
        self.goal = torch.where(d, goal, self.goal)
        self.offset = torch.where(d, offset, self.offset)
        self.vel = torch.where(d, torch.zeros_like(self.vel), self.vel)
        self.t = torch.where(done, torch.zeros_like(self.t), self.t)
        return self.observations(), reward, terminated, truncated, {"final_obs": final}

    def state_dict(self) -> dict:
        return {k: getattr(self, k).clone() for k in ("pos", "vel", "goal", "offset", "t")} | {"gen": self.gen.get_state()}

    def load_state_dict(self, s: dict) -> None:
        for k in ("pos", "vel", "goal", "offset", "t"):
            setattr(self, k, s[k].clone())
        self.gen.set_state(s["gen"])


def teacher_weights(sign: float = 1.0) -> torch.Tensor:
    """[4, 8] gain on [pos, vel, goal, offset]: mu[:2] = 2 (sign goal - pos) - vel, mu[2:] = 0.5 (goal - pos); no
    weight on the privileged offset, so proprio + goal determine the teacher's mean exactly."""
    w = torch.zeros(ACTION_DIM, TEACHER_DIM)
    for i in range(2):
        w[i, i], w[i, 2 + i], w[i, 4 + i] = -2.0, -1.0, 2.0 * sign
        w[2 + i, i], w[2 + i, 4 + i] = -0.5, 0.5
    return w


def linear_teacher(sign: float = 1.0) -> ActorCritic:
    """A teacher whose mu is exactly ``teacher_weights(sign) @ obs`` (its normaliser at mean 0, var 1)."""
    t = ActorCritic(TEACHER_DIM, ACTION_DIM, LINEAR)
    with torch.no_grad():
        t.actor[0].weight.copy_(teacher_weights(sign) * (1.0 + 1e-5) ** 0.5)
        t.actor[0].bias.zero_()
    return t
