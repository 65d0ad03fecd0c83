# SPDX-License-Identifier: MIT
"""Policy adapters: how each run kind turns an env observation into deterministic actions (evaluation, rollouts).

An adapter reads only its role's observation groups (``groups``; ``camera``: it needs the image group too):

* :class:`TeacherAdapter` - teacher and generalist runs: ``ActorCritic`` on the ``teacher`` group, its mean
  action (``None``: zero actions).
* :class:`StudentAdapter` - student runs (docs/student.md#evaluation): the world model's filter step on [proprio | goal], the
  image and the previously executed action (restarting at every episode start), then the student's deterministic
  mean mu_S of [proprio | goal | phi]. It never reads the teacher or privileged groups. A direct visual student
  (``world_model=None``, a :class:`~dreamwarp.models.direct_student.DirectStudentPolicy`, docs/student.md#direct-visual-students) reads
  the image itself as phi: no filter, its encoder is part of the policy.
* :class:`DreamerAdapter` - the single-stage Dreamer baseline (train-dreamer): the same filter step on [proprio | goal],
  the image and a_{t-1}, then the actor's deterministic mode tanh(mean) of feat = [stoch, deter].

Protocol: ``reset(num_envs, num_actions, device)`` before the first step (every env starts an episode);
``act(obs) -> actions [N, A]``; ``episode_start(mask [N] bool)`` after an auto-reset (the filter restarts those
envs); ``executed(actions)`` when the env executed other actions than the adapter's (a shadowing student).
:func:`policy_returns` rolls any adapter out with auto-reset for reward, episode length and return statistics.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import torch

from dreamwarp.learn.world_model.filter import WorldModelFilter
from dreamwarp.models.actor_critic import ActorCritic
from dreamwarp.models.dreamer_actor_critic import GaussianActor
from dreamwarp.models.student_policy import StudentPolicy
from dreamwarp.models.world_model import WorldModel


class PolicyAdapter(Protocol):
    groups: tuple[str, ...]  # observation groups the policy reads (besides the image when ``camera``)
    camera: bool  # needs the env's camera (image group)

    def reset(self, num_envs: int, num_actions: int, device: str | torch.device) -> None: ...

    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor: ...

    def episode_start(self, mask: torch.Tensor) -> None: ...

    def executed(self, actions: torch.Tensor) -> None: ...


class TeacherAdapter:
    """Teacher / generalist: mean action of an :class:`ActorCritic` on the ``teacher`` group [N, 3198] (None: zeros)."""

    groups = ("teacher",)
    camera = False

    def __init__(self, policy: ActorCritic | None, group: str = "teacher") -> None:
        self.policy, self.group = policy, group
        self._zeros: torch.Tensor | None = None

    def reset(self, num_envs: int, num_actions: int, device: str | torch.device) -> None:
        self._zeros = torch.zeros(num_envs, num_actions, device=device)

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        if self.policy is None:
            if self._zeros is None:
                raise RuntimeError("TeacherAdapter: call reset() before act()")
            return self._zeros
        return self.policy.act(obs[self.group], deterministic=True).mu

    def episode_start(self, mask: torch.Tensor) -> None:
        pass  # memoryless

    def executed(self, actions: torch.Tensor) -> None:
        pass


class StudentAdapter:
    """The vision student (see the module docstring): filter -> phi [N, F], then mu_S [N, A].

    Args:
        policy: the student (eval mode; ``mu`` never applies dropout unless asked).
        world_model: the world model whose features the student reads; None: a direct student (phi = the image).
        sample: the filter samples the posterior (G.3, DreamMimic) or takes its mode; None = the world model's setting.
        action_clip: the env executes actions clamped to +-1 (B.5): the filter's a_{t-1}.
    """

    groups = ("proprio", "goal")
    camera = True

    def __init__(self, policy: StudentPolicy, world_model: WorldModel | None, *, sample: bool | None = None,
                 action_clip: float = 1.0, proprio_group: str = "proprio", goal_group: str = "goal",
                 image_group: str = "image") -> None:
        self.policy, self.model, self.sample, self.clip = policy, world_model, sample, action_clip
        self.proprio_group, self.goal_group, self.image_group = proprio_group, goal_group, image_group
        self.filter: WorldModelFilter | None = None
        self.prev_action: torch.Tensor | None = None  # a_{t-1} executed [N, A]
        self.is_first: torch.Tensor | None = None  # [N] bool: the next observation starts an episode
        self.phi: torch.Tensor | None = None  # the last phi [N, F] (for tests and diagnostics)

    def reset(self, num_envs: int, num_actions: int, device: str | torch.device) -> None:
        self.filter = WorldModelFilter(self.model, num_envs, self.sample) if self.model is not None else None
        self.prev_action = torch.zeros(num_envs, num_actions, device=device)
        self.is_first = torch.ones(num_envs, dtype=torch.bool, device=device)

    def _group(self, obs: Mapping[str, torch.Tensor], name: str) -> torch.Tensor:
        if name not in obs:
            raise KeyError(f"StudentAdapter: observation group {name!r} missing (groups: {sorted(obs)}); a student env "
                           "needs camera=True and the groups proprio, goal")
        return obs[name]

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        if self.prev_action is None or self.is_first is None or (self.filter is None and self.model is not None):
            raise RuntimeError("StudentAdapter: call reset() before act()")
        proprio, goal = self._group(obs, self.proprio_group), self._group(obs, self.goal_group)
        if self.filter is None:  # a direct student: the image is phi
            self.phi = self._group(obs, self.image_group).flatten(1).to(torch.float32)
        else:
            image = self._group(obs, self.image_group) if self.model.cfg.encoder.use_image else None
            wm_goal = self.policy.world_model_goal(goal)  # the goal the student reads (object pose only: 14)
            self.phi = self.filter.step(torch.cat([proprio, wm_goal], dim=-1), image, self.prev_action, self.is_first)
        mu = self.policy.mu(self.policy.pack(proprio, goal, self.phi))
        self.prev_action = mu.clamp(-self.clip, self.clip)
        self.is_first = torch.zeros_like(self.is_first)
        return mu

    def episode_start(self, mask: torch.Tensor) -> None:
        if self.is_first is None:
            raise RuntimeError("StudentAdapter: call reset() first")
        self.is_first = self.is_first | mask

    def executed(self, actions: torch.Tensor) -> None:
        self.prev_action = actions.clamp(-self.clip, self.clip)


class DreamerAdapter:
    """The Dreamer baseline: posterior filter of [proprio | goal] + image (restarted at episode starts) -> feat
    [N, F] -> the actor's mode [N, A]. ``sample``: the filter samples the posterior (None = the world model's setting)."""

    camera = True

    def __init__(self, actor: GaussianActor, world_model: WorldModel, *, groups: tuple[str, ...] = ("proprio", "goal"),
                 image_group: str = "image", sample: bool | None = None, action_clip: float = 1.0) -> None:
        self.actor, self.model, self.groups, self.image_group = actor, world_model, tuple(groups), image_group
        self.sample = world_model.cfg.replay.filter_sample if sample is None else sample
        self.clip = action_clip
        self.state = None
        self.prev_action: torch.Tensor | None = None
        self.is_first: torch.Tensor | None = None

    def reset(self, num_envs: int, num_actions: int, device: str | torch.device) -> None:
        self.state = self.model.rssm.initial(num_envs)
        self.prev_action = torch.zeros(num_envs, num_actions, device=device)
        self.is_first = torch.ones(num_envs, dtype=torch.bool, device=device)

    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        if self.state is None or self.prev_action is None or self.is_first is None:
            raise RuntimeError("DreamerAdapter: call reset() before act()")
        missing = [g for g in self.groups if g not in obs]
        if missing:
            raise KeyError(f"DreamerAdapter: observation groups {missing} missing (groups: {sorted(obs)})")
        prop = torch.cat([obs[g] for g in self.groups], dim=-1)
        image = obs[self.image_group] if self.model.cfg.encoder.use_image else None
        m = self.model
        embed = m.embed(prop, image, self.prev_action)
        self.state, _ = m.rssm.obs_step(self.state, self.prev_action, embed, self.is_first, self.sample)
        action = self.actor(m.rssm.features(self.state)).mode
        self.prev_action = action.clamp(-self.clip, self.clip)
        self.is_first = torch.zeros_like(self.is_first)
        return action

    def episode_start(self, mask: torch.Tensor) -> None:
        if self.is_first is None:
            raise RuntimeError("DreamerAdapter: call reset() first")
        self.is_first = self.is_first | mask

    def executed(self, actions: torch.Tensor) -> None:
        self.prev_action = actions.clamp(-self.clip, self.clip)


@torch.no_grad()
def policy_returns(env: Any, adapter: PolicyAdapter, steps: int, *, seed: int = 0) -> dict[str, float]:
    """Mean per-step reward, mean episode length and mean episode return of ``adapter``'s deterministic actions over
    ``steps`` control steps of a HoiEnv from a reset (auto-reset on); episodes still running count with their length
    and return so far.

    Every call starts from the same states: the env's generator is reseeded with ``seed`` and its physical-state
    buffer (which rollouts update, changing later start states) is restored afterwards, so calls with different
    policies on one env compare them on identical episode starts."""
    psi = env.psi.state_dict()
    env.generator.manual_seed(seed)
    total = torch.zeros((), device=env.device)
    lengths, returns, count = (torch.zeros((), device=env.device) for _ in range(3))
    try:
        obs = env.reset()
        adapter.reset(env.num_envs, env.num_actions, env.device)
        for _ in range(steps):
            obs, r, term, trunc, info = env.step(adapter.act(obs))
            total += r.mean()
            done = term | trunc
            adapter.episode_start(done)
            lengths += (info["episode_length"] * done).sum()
            returns += (info["episode_return"] * done).sum()
            count += done.sum()
    finally:
        env.psi.load_state_dict(psi)
    n = count + env.num_envs
    return {"reward_per_step": float(total / steps), "episode_length": float((lengths + env.episode_length.float().sum()) / n),
            "episode_return": float((returns + env.episode_return.sum()) / n)}


def rollout_returns(env: Any, policy: ActorCritic | None, steps: int, *, seed: int = 0) -> dict[str, float]:
    """Mean per-step reward, mean episode length and mean episode return of ``policy`` (deterministic
    mean; None = zero actions) over ``steps`` control steps from a reset; episodes still running count
    with their length and return so far.

    Every call starts from the same states: the env's generator is reseeded with ``seed`` and its
    physical-state buffer (which rollouts update, changing later start states) is restored afterwards,
    so calls with different policies on one env compare them on identical episode starts
    (:func:`policy_returns` with the teacher's adapter).
    """
    return policy_returns(env, TeacherAdapter(policy), steps, seed=seed)
