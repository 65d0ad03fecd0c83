# SPDX-License-Identifier: MIT
"""The single-stage Dreamer baseline (docs/student.md#dreamer-baseline; DreamMimic Tables I/II "Dreamer (single-stage)"): the RSSM
world model and a DreamerV3 actor-critic trained in imagination on the task reward; no teacher.

The algorithm fits :class:`~dreamwarp.learn.runners.on_policy.OnPolicyRunner` (an iteration = ``horizon`` env steps,
then the gradient steps due):

* ``act(obs)``: the world model filters o_t (posterior sample, from z_{t-1} and the executed a_{t-1}; restarting
  where an episode starts), o_t's record goes to the replay (arrival convention of :mod:`dreamwarp.models.wm_batch`:
  a_{t-1}, r_{t-1}, is_first), and the actor draws a_t ~ pi(. | feat_t). The world model reads the concatenated
  ``prop_groups`` (HoiEnv: proprio | goal = 1195) and the ``image`` group; no teacher or privileged group.
* ``process_env_step``: ended envs' terminal observations (``info["final_obs"]``, is_terminal where terminated) go
  to the replay before the next episode's first record; a_t clamped to +-1 (what the env executed) and r_t are kept.
* ``update()``: ``replay.train_ratio`` replayed sequence-steps per env-step (v1 ``run.train_ratio``) after
  ``replay.warmup_env_steps``; each gradient step trains the world model on a ``batch x length`` replay batch (its
  loss L_wm plus the continuation head's BCE on 1 - is_terminal, one Adam: the world model's optimiser settings),
  then the actor-critic from every posterior state of that batch
  (:class:`~dreamwarp.learn.algorithms.imagination.ImaginationActorCritic`), as v1's ``Agent.train``.

The world model needs its reward head; its privileged, contact and object-state heads are off in the Dreamer run
(no privileged input), and the replay stores none of their targets (zeros are handed to the loss, which reads none).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F

from dreamwarp.learn.algorithms.imagination import (
    ImaginationActorCritic,
    ImaginationConfig,
)
from dreamwarp.learn.world_model.replay import SequenceReplay
from dreamwarp.learn.world_model.trainer import UpdateSchedule, _all_ranks
from dreamwarp.models.dreamer_actor_critic import (
    ContinueHead,
    DreamerNetConfig,
    GaussianActor,
    TwoHotCritic,
)
from dreamwarp.models.rssm import RSSMState
from dreamwarp.models.wm_batch import fields_for
from dreamwarp.models.world_model import WorldModel

PRIVILEGED_FIELDS = ("obj_state", "ig", "obj_contact")  # head targets of the heads a Dreamer world model does not have


@dataclass(frozen=True)
class DreamerConfig:
    """The loop around the world model and the imagination actor-critic (replay sizes: the world model's
    ``replay`` settings)."""

    horizon: int = 16  # ours: env steps per iteration (logging / checkpoint cadence only; updates follow train_ratio)
    prop_groups: tuple[str, ...] = ("proprio", "goal")  # docs/student.md#dreamer-baseline: the student's non-privileged inputs
    image_group: str = "image"
    cont_scale: float = 1.0  # v1 loss_scales.cont
    action_clip: float = 1.0  # B.5: the env executes actions clamped to +-1 (the runner clamps)
    save_replay: bool = True  # ours: the replay in the checkpoint (exact resume)
    nets: DreamerNetConfig = field(default_factory=DreamerNetConfig)
    imagination: ImaginationConfig = field(default_factory=ImaginationConfig)

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"DreamerConfig.horizon must be >= 1, got {self.horizon}")
        if not self.prop_groups:
            raise ValueError("DreamerConfig.prop_groups must name at least one observation group")


class Dreamer:
    """World model + continuation head + imagination actor-critic for ``num_envs`` envs (see the module docstring)."""

    def __init__(self, world_model: WorldModel, cfg: DreamerConfig, num_envs: int,
                 device: str | torch.device = "cpu") -> None:
        wcfg = world_model.cfg
        if not wcfg.heads.reward:
            raise ValueError("the Dreamer baseline's world model needs its reward head (heads.reward = True)")
        self.cfg, self.num_envs, self.device = cfg, num_envs, torch.device(device)
        self.horizon = cfg.horizon
        self.iteration = 0
        self.wm = world_model.to(self.device)
        feat = wcfg.feat_dim
        self.cont_head = ContinueHead(feat, cfg.nets).to(self.device)
        self.actor = GaussianActor(feat, wcfg.action_dim, cfg.nets).to(self.device)
        self.critic = TwoHotCritic(feat, cfg.nets).to(self.device)
        self.ac = ImaginationActorCritic(self.wm, self.cont_head, self.actor, self.critic, cfg.imagination)
        o = wcfg.optim
        self.wm_params = list(self.wm.parameters()) + list(self.cont_head.parameters())
        self.wm_opt = torch.optim.Adam(self.wm_params, lr=o.lr, eps=o.eps, weight_decay=o.weight_decay)
        r = wcfg.replay
        self.spec = {k: v for k, v in fields_for(wcfg).items() if k not in PRIVILEGED_FIELDS}
        self.replay = SequenceReplay(num_envs, r.capacity, self.spec, self.device, r.image_dtype)
        self.schedule = UpdateSchedule(r.train_ratio, r.batch, r.length, r.warmup_env_steps)
        self.wm_updates, self.skipped = 0, 0
        self._zero_targets = {"obj_state": torch.zeros(wcfg.heads.obj_state_dim, device=self.device),
                              "ig": torch.zeros(wcfg.heads.ig_dim, device=self.device),
                              "obj_contact": torch.zeros((), device=self.device)}
        n, a = num_envs, wcfg.action_dim
        with torch.no_grad():
            self.state = self.wm.rssm.initial(n).map(lambda x: x.clone())
        self.prev_action = torch.zeros(n, a, device=self.device)  # a_{t-1} executed (clamped)
        self.last_reward = torch.zeros(n, device=self.device)  # r_{t-1}
        self.is_first = torch.ones(n, dtype=torch.bool, device=self.device)
        self.dropped_terminal = torch.zeros((), device=self.device)
        self._action = torch.zeros(n, a, device=self.device)

    # ------------------------------------------------------------------ inputs
    def inputs(self, obs: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(prop [N, P] = the prop groups concatenated, image [N, C, H, W] or None)."""
        missing = [g for g in self.cfg.prop_groups if g not in obs]
        if missing:
            raise KeyError(f"Dreamer: observation groups {missing} missing (groups: {sorted(obs)})")
        prop = torch.cat([obs[g] for g in self.cfg.prop_groups], dim=-1)
        if prop.shape[-1] != self.wm.cfg.prop_dim:
            raise ValueError(f"Dreamer: the groups {list(self.cfg.prop_groups)} have {prop.shape[-1]} values, the world "
                             f"model's prop_dim is {self.wm.cfg.prop_dim}")
        image = None
        if "image" in self.spec:
            if self.cfg.image_group not in obs:
                raise KeyError(f"Dreamer: the world model reads images but the observation has no "
                               f"{self.cfg.image_group!r} group (groups: {sorted(obs)}; HoiEnv needs camera=True)")
            image = obs[self.cfg.image_group]
        return prop, image

    def _record(self, prop: torch.Tensor, image: torch.Tensor | None, prev_action: torch.Tensor, reward: torch.Tensor,
                is_first: torch.Tensor, is_terminal: torch.Tensor) -> dict[str, torch.Tensor]:
        rec = {"prop": prop, "prev_action": prev_action, "reward": reward, "is_first": is_first, "is_terminal": is_terminal}
        if image is not None:
            rec["image"] = image
        return rec

    # ------------------------------------------------------------------ runner protocol: acting
    @torch.no_grad()
    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Filter o_t, record it, draw a_t ~ pi(. | feat_t) -> [N, A]."""
        prop, image = self.inputs(obs)
        m, first = self.wm, self.is_first
        embed = m.embed(prop, image, self.prev_action)
        self.state, _ = m.rssm.obs_step(self.state, self.prev_action, embed, first, m.cfg.replay.filter_sample)
        zero_a = torch.zeros_like(self.prev_action)
        self.replay.add(self._record(prop, image, torch.where(first[:, None], zero_a, self.prev_action),
                                     torch.where(first, torch.zeros_like(self.last_reward), self.last_reward), first,
                                     torch.zeros_like(first)))
        self.schedule.observe(self.num_envs)
        self._action = self.actor(m.rssm.features(self.state)).rsample()
        return self._action

    @torch.no_grad()
    def process_env_step(self, next_obs: Mapping[str, torch.Tensor], reward: torch.Tensor, terminated: torch.Tensor,
                         truncated: torch.Tensor, info: Mapping[str, Any]) -> None:
        done = terminated | truncated
        c = self.cfg.action_clip
        executed = self._action.clamp(-c, c)
        r = reward.to(torch.float32)
        if "final_obs" not in info:
            raise KeyError("Dreamer: the env's info has no 'final_obs' (terminal observations)")
        prop, image = self.inputs(info["final_obs"])
        rec = self._record(prop, image, executed, r, torch.zeros_like(done), terminated.clone())
        finite = torch.ones_like(done)
        for v in rec.values():
            if v.is_floating_point():
                finite = finite & torch.isfinite(v).reshape(self.num_envs, -1).all(-1)
        self.dropped_terminal = self.dropped_terminal + (done & ~finite).sum()
        self.replay.add(rec, mask=done & finite)
        self.prev_action, self.last_reward, self.is_first = executed, r, done.clone()

    def compute_returns(self, last_obs: Mapping[str, torch.Tensor]) -> None:
        """Nothing to do: the returns are computed in imagination."""

    # ------------------------------------------------------------------ updates
    def batch(self) -> dict[str, torch.Tensor]:
        """A replay batch [L, B] with zero targets for the heads the Dreamer world model lacks."""
        r = self.wm.cfg.replay
        b = self.replay.sample(r.batch, r.length)
        lead = b["is_first"].shape
        for k, z in self._zero_targets.items():
            b[k] = z.expand(*lead, *z.shape)
        return b

    def world_model_step(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], RSSMState | None]:
        """One world-model + continuation-head step -> (detached terms, posterior states [L, B], None if skipped)."""
        finite = torch.stack([torch.isfinite(v).all() for v in batch.values() if v.is_floating_point()]).all()
        if not _all_ranks(finite):
            self.skipped += 1
            return {}, None
        self.wm.train()
        self.wm.update_normalizers(batch)
        out = self.wm.loss(batch)
        logit = self.cont_head(self.wm.rssm.features(out.post))
        cont_loss = F.binary_cross_entropy_with_logits(logit, 1.0 - batch["is_terminal"].float())
        loss = out.loss + self.cfg.cont_scale * cont_loss
        self.wm_opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(self.wm_params, self.wm.cfg.optim.grad_clip)
        terms = {f"wm/{k}": v for k, v in out.terms.items()}
        terms.update({"wm/cont": cont_loss.detach(), "wm/grad_norm": gnorm.detach(), "wm/loss": loss.detach()})
        if not _all_ranks(torch.isfinite(loss.detach()) & torch.isfinite(gnorm)):
            self.wm_opt.zero_grad(set_to_none=True)
            self.skipped += 1
            return terms, None
        self.wm_opt.step()
        self.wm_opt.zero_grad(set_to_none=True)
        self.wm_updates += 1
        return terms, out.post.detach()

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """World model, then actor and critic from every posterior state of ``batch``."""
        terms, post = self.world_model_step(batch)
        if post is not None:
            start = post.map(lambda x: x.reshape(-1, *x.shape[2:]))
            start_cont = 1.0 - batch["is_terminal"].float().reshape(-1)
            terms.update({f"ac/{k}": v for k, v in self.ac.train_step(start, start_cont).items()})
        return terms

    def update(self) -> dict[str, torch.Tensor]:
        """The gradient steps due -> means of their terms and the counters (device tensors)."""
        r = self.wm.cfg.replay
        n = self.schedule.take()
        sums: dict[str, torch.Tensor] = {}
        counts: dict[str, int] = {}
        if n and self.replay.ready(r.length + 1):
            for _ in range(n):
                for k, v in self.train_step(self.batch()).items():
                    sums[k] = sums.get(k, 0.0) + v
                    counts[k] = counts.get(k, 0) + 1
        out = {k: v / counts[k] for k, v in sums.items()}
        out["wm/updates"] = torch.tensor(float(self.wm_updates))
        out["ac/updates"] = torch.tensor(float(self.ac.updates))
        out["skipped"] = torch.tensor(float(self.skipped))
        out["dropped_terminal"] = self.dropped_terminal.clone()
        self.iteration += 1
        return out

    # ------------------------------------------------------------------ runner protocol: modes and state
    def _modules(self) -> list[torch.nn.Module]:
        return [self.wm, self.cont_head, self.actor, self.critic]

    def train_mode(self) -> None:
        for m in self._modules():
            m.train()

    def eval_mode(self) -> None:
        for m in self._modules():
            m.eval()

    def seed(self, seed: int) -> None:
        self.replay.generator.manual_seed(seed)

    def state_dict(self) -> dict[str, Any]:
        s = self.state
        return {"iteration": self.iteration, "wm": self.wm.state_dict(), "cont_head": self.cont_head.state_dict(),
                "wm_opt": self.wm_opt.state_dict(), "ac": self.ac.state_dict(), "schedule": self.schedule.state_dict(),
                "wm_updates": self.wm_updates, "skipped": self.skipped,
                "replay": self.replay.state_dict() if self.cfg.save_replay else None,
                "filter": {"deter": s.deter.clone(), "stoch": s.stoch.clone(), "probs": s.probs.clone()},
                "prev_action": self.prev_action.clone(), "last_reward": self.last_reward.clone(),
                "is_first": self.is_first.clone(), "dropped_terminal": self.dropped_terminal.clone()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        f = state["filter"]
        if tuple(f["deter"].shape[:1]) != (self.num_envs,):
            raise ValueError(f"Dreamer.load_state_dict: filter state for {f['deter'].shape[0]} envs, this run has "
                             f"{self.num_envs}")
        dev = self.device
        self.iteration = int(state["iteration"])
        self.wm.load_state_dict(state["wm"])
        self.cont_head.load_state_dict(state["cont_head"])
        self.wm_opt.load_state_dict(state["wm_opt"])
        self.ac.load_state_dict(state["ac"])
        self.schedule.load_state_dict(state["schedule"])
        self.wm_updates, self.skipped = int(state["wm_updates"]), int(state["skipped"])
        if state["replay"] is not None:
            self.replay.load_state_dict(state["replay"])
        self.state = RSSMState(f["deter"].to(dev).clone(), f["stoch"].to(dev).clone(), f["probs"].to(dev).clone())
        self.prev_action = state["prev_action"].to(dev).clone()
        self.last_reward = state["last_reward"].to(dev).clone()
        self.is_first = state["is_first"].to(dev).clone()
        self.dropped_terminal = state["dropped_terminal"].to(dev).clone()

