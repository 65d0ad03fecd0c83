# SPDX-License-Identifier: MIT
"""The world model inside the student's loop (docs/student.md#world-model-in-the-loop).

Per control step, for the observation o_t the env returned:

* ``observe(obs)`` filters o_t (posterior, sampled: G.3) from z_{t-1} with the previously *executed* action a_{t-1}
  (restarting where ``is_first``) and returns phi_t [N, F]; ``latent`` is the posterior z_t = (h_t, s_t) the
  update's latent distillation starts from. With training on, o_t's record (arrival convention of
  :mod:`dreamwarp.models.wm_batch`: a_{t-1}, r_{t-1}, is_first) goes to the replay.
* ``peek(obs, prev_action, is_first)`` is the same step without committing it (phi of a terminal observation for
  the truncation bootstrap, of the rollout's last observation for GAE).
* ``arrive(action, reward, terminated, truncated, final_obs)`` after ``env.step``: ended envs' terminal records
  (``info["final_obs"]``; is_terminal where terminated) go to the replay before the new episode's first record
  (:mod:`dreamwarp.learn.world_model.replay`), unless non-finite (a ``nonfinite`` failure; counted, as
  ``record-rollouts`` does); then a_t, r_t and is_first = done are kept for the next ``observe``.

The previous action at an episode's first step is 0 everywhere (one convention): the filter's input, the replay's
record and a peek all get zeros, as DreamMimic's is_first reset implies (``arrive`` zeroes a_t of ended envs, and
:class:`WorldModelFilter` zeroes it where is_first whatever it is given).

The world model's "prop" is concat(proprio, goal) = 1195, as ``record-rollouts`` writes it
(:func:`dreamwarp.learn.rollouts.record.wm_records`), so an offline-trained model can be warm-started; its head
targets come from the ``privileged`` group [obj_state 13 | IG | object contact 1]. The replay holds the last
``capacity`` (64) steps of every env, teacher- and student-driven alike (docs/student.md#open-questions, DreamMimic: all envs).

Training (``OnlineWMConfig.train``): ``update()`` once per PPO iteration runs the gradient steps due,
``updates_per_iteration`` (G.3: 2) of ``replay.batch x replay.length`` (8 x 16) sequences per iteration after
``warmup_env_steps`` (G.3: 8192) recorded env-steps, with its own Adam (:class:`WMTrainer`); the policy's losses
never reach it (phi is detached, the latent distillation freezes the RSSM). The head-target normalisers are frozen
once the student starts (``freeze_head_normalizers="start"``, docs/student.md#frozen-head-normalisers), so phi's normalised predictions keep
their meaning; ``"first_update"`` lets the first update fit them (a world model not warm-started), ``"never"``
keeps updating them. No call per step syncs with the host. Under torchrun every rank runs the same number of
gradient steps per iteration (the fewest any rank is due), whose gradients and head statistics :class:`WMTrainer`
averages over the ranks.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

from dreamwarp.distributed import is_distributed
from dreamwarp.learn.world_model.filter import WorldModelFilter
from dreamwarp.learn.world_model.replay import SequenceReplay
from dreamwarp.learn.world_model.trainer import UpdateSchedule, WMTrainer
from dreamwarp.models.rssm import RSSMState
from dreamwarp.models.wm_batch import fields_for
from dreamwarp.models.world_model import WorldModel

log = logging.getLogger(__name__)

FREEZE_MODES = ("start", "first_update", "never")


@dataclass(frozen=True)
class OnlineWMConfig:
    """The world model in the student's loop; defaults = DreamMimic (docs/student.md#world-model-in-the-loop)."""

    train: bool = True  # G.3: keeps training on student experience; False = frozen (eval, ablations)
    updates_per_iteration: int = 2  # G.3 train_steps_per_epoch (one PPO epoch = one iteration here)
    warmup_env_steps: int | None = None  # None = the world model's replay.warmup_env_steps (G.3: 8192)
    freeze_head_normalizers: str = "start"  # docs/student.md#frozen-head-normalisers (ours, not in the paper)
    save_replay: bool = True  # ours: the replay in the checkpoint (exact resume; ~450 MB at 1024 envs x 64 steps)
    action_clip: float = 1.0  # B.5: the env executes the policy's action clamped to +-1 (runner, HoiEnv)
    proprio_group: str = "proprio"
    goal_group: str = "goal"
    image_group: str = "image"
    privileged_group: str = "privileged"

    def __post_init__(self) -> None:
        if self.freeze_head_normalizers not in FREEZE_MODES:
            raise ValueError(f"OnlineWMConfig.freeze_head_normalizers must be one of {FREEZE_MODES}, got "
                             f"{self.freeze_head_normalizers!r}")
        if self.updates_per_iteration < 0:
            raise ValueError(f"OnlineWMConfig.updates_per_iteration must be >= 0, got {self.updates_per_iteration}")


def _group(obs: Mapping[str, torch.Tensor], name: str, where: str) -> torch.Tensor:
    if name not in obs:
        raise KeyError(f"{where}: observation group {name!r} missing (groups: {sorted(obs)}); the student's env needs "
                       "camera=True and the groups teacher, proprio, goal, privileged")
    return obs[name]


def _fewest_on_any_rank(n: int, device: torch.device) -> int:
    """The smallest ``n`` over the torchrun ranks (``n`` itself for one process; one small all-reduce otherwise)."""
    if not is_distributed():
        return n
    t = torch.tensor([float(n)], device=device)
    torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MIN)
    return int(t.item())


def _finite(x: torch.Tensor) -> torch.Tensor:
    return torch.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0) if x.is_floating_point() else x


class OnlineWorldModel:
    """Filter, replay records and training cadence of ``model`` for ``num_envs`` envs (see the module docstring).

    Args:
        model: the world model (moved to ``device``); warm-start it from an offline ``train-wm`` run.
        cfg: the loop settings.
        num_envs: N.
        horizon: env steps per PPO iteration (sets the replay ratio of ``updates_per_iteration``).
    """

    def __init__(self, model: WorldModel, cfg: OnlineWMConfig, num_envs: int, horizon: int,
                 device: str | torch.device = "cpu", goal_index: torch.Tensor | None = None) -> None:
        self.cfg, self.num_envs, self.device = cfg, num_envs, torch.device(device)
        # the goal columns the world model reads (the student's: StudentPolicy.goal_index; None: the whole group)
        self.goal_index = None if goal_index is None else goal_index.to(self.device)
        self.model = model.to(self.device)
        mc = model.cfg
        self.filter = WorldModelFilter(self.model, num_envs)
        self.spec = fields_for(mc)
        self.trainer: WMTrainer | None = None
        if cfg.train:
            r = mc.replay
            replay = SequenceReplay(num_envs, r.capacity, self.spec, self.device, r.image_dtype)
            self.trainer = WMTrainer(self.model, replay)
            warm = r.warmup_env_steps if cfg.warmup_env_steps is None else cfg.warmup_env_steps
            ratio = cfg.updates_per_iteration * r.batch * r.length / (horizon * num_envs)
            self.trainer.schedule = UpdateSchedule(ratio, r.batch, r.length, warm)
        self._apply_freeze(first_update_done=False)
        if self.model.normalizers_frozen and any(float(n.count) == 0 for n in self.model.heads.norms.values()):
            log.warning("the world model's head normalisers are frozen without statistics (not warm-started from an "
                        "offline run?): phi's predictions are in raw target units; consider freeze_head_normalizers="
                        "'first_update'")
        n, a = num_envs, mc.action_dim
        self.prev_action = torch.zeros(n, a, device=self.device)  # a_{t-1} executed (clamped)
        self.last_reward = torch.zeros(n, device=self.device)  # r_{t-1}
        self.is_first = torch.ones(n, dtype=torch.bool, device=self.device)  # o_t starts an episode
        self.dropped_terminal = torch.zeros((), device=self.device)  # non-finite terminal records not stored

    # ------------------------------------------------------------------ inputs
    @property
    def latent(self) -> RSSMState:
        """The committed posterior z_t [N] (detached)."""
        return self.filter.latent

    @property
    def feature_dim(self) -> int:
        return self.model.feature_dim

    def inputs(self, obs: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(prop = [proprio | goal] [N, P] (the goal's ``goal_index`` columns), image [N, C, H, W] or None) of an
        observation dict."""
        c, w = self.cfg, "OnlineWorldModel"
        goal = _group(obs, c.goal_group, w)
        goal = goal if self.goal_index is None else goal.index_select(-1, self.goal_index)
        prop = torch.cat([_group(obs, c.proprio_group, w), goal], dim=-1)
        if prop.shape[-1] != self.model.cfg.prop_dim:
            raise ValueError(f"OnlineWorldModel: proprio + goal have {prop.shape[-1]} values, the world model's "
                             f"prop_dim is {self.model.cfg.prop_dim}")
        image = _group(obs, c.image_group, w) if "image" in self.spec else None
        return prop, image

    def _record(self, obs: Mapping[str, torch.Tensor], prop: torch.Tensor, image: torch.Tensor | None,
                prev_action: torch.Tensor, reward: torch.Tensor, is_first: torch.Tensor,
                is_terminal: torch.Tensor) -> dict[str, torch.Tensor]:
        """One replay record per env (record_rollouts.wm_records layout of the privileged group)."""
        priv = _group(obs, self.cfg.privileged_group, "OnlineWorldModel")
        h = self.model.cfg.heads
        if priv.shape[-1] != h.privileged_dim:
            raise ValueError(f"OnlineWorldModel: privileged group has width {priv.shape[-1]}, the world model's heads "
                             f"expect {h.privileged_dim} (obj_state {h.obj_state_dim} + IG {h.ig_dim} + contact 1)")
        o = h.obj_state_dim
        rec = {"prop": prop, "prev_action": prev_action, "reward": reward, "is_first": is_first,
               "is_terminal": is_terminal, "obj_state": priv[:, :o], "ig": priv[:, o:-1], "obj_contact": priv[:, -1]}
        if image is not None:
            rec["image"] = image
        return rec

    # ------------------------------------------------------------------ per step
    @torch.no_grad()
    def observe(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Commit the filter step of o_t -> phi_t [N, F]; with training on, o_t's record goes to the replay."""
        prop, image = self.inputs(obs)
        phi = self.filter.step(prop, image, self.prev_action, self.is_first)
        if self.trainer is not None:
            zero_a = torch.zeros_like(self.prev_action)
            first = self.is_first
            rec = self._record(obs, prop, image, torch.where(first[:, None], zero_a, self.prev_action),
                               torch.where(first, torch.zeros_like(self.last_reward), self.last_reward), first,
                               torch.zeros_like(first))
            self.trainer.record(rec)
        return phi

    @torch.no_grad()
    def peek(self, obs: Mapping[str, torch.Tensor], prev_action: torch.Tensor, is_first: torch.Tensor) -> torch.Tensor:
        """phi [N, F] of a filter step from the committed z on ``obs`` (non-finite values -> 0) without committing."""
        m = self.model
        prop, image = self.inputs(obs)
        prop, image = _finite(prop), None if image is None else _finite(image)
        prev_action = torch.where(is_first[:, None], torch.zeros_like(prev_action), prev_action)  # as ``observe``
        embed = m.embed(prop, image, prev_action)
        state, _ = m.rssm.obs_step(self.filter.state, prev_action, embed, is_first, self.filter.sample)
        return m.features(state)

    @torch.no_grad()
    def arrive(self, action: torch.Tensor, reward: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
               final_obs: Mapping[str, torch.Tensor] | None) -> None:
        """After ``env.step(action)``: terminal records of ended envs, then keep a_t (clamped), r_t, is_first."""
        done = terminated | truncated
        executed = self.executed(action)
        r = reward.to(torch.float32)
        if self.trainer is not None:
            if final_obs is None:
                raise KeyError("OnlineWorldModel.arrive: the env's info has no 'final_obs' (terminal observations)")
            prop, image = self.inputs(final_obs)
            rec = self._record(final_obs, prop, image, executed, r, torch.zeros_like(done), terminated.clone())
            finite = torch.ones_like(done)
            for v in rec.values():
                if v.is_floating_point():
                    finite = finite & torch.isfinite(v).reshape(self.num_envs, -1).all(-1)
            self.dropped_terminal = self.dropped_terminal + (done & ~finite).sum()
            self.trainer.record(rec, mask=done & finite)
        # the next observation of an ended env starts an episode: its a_{t-1} is 0 (the replay's record and
        # DreamMimic's is_first reset), not the last episode's action
        self.prev_action = torch.where(done[:, None], torch.zeros_like(executed), executed)
        self.last_reward, self.is_first = r, done.clone()

    def executed(self, action: torch.Tensor) -> torch.Tensor:
        """The action the env executes: clamped to +-action_clip."""
        c = self.cfg.action_clip
        return action.clamp(-c, c)

    def reset_episodes(self) -> None:
        """Every env starts a new episode at the next ``observe`` (after an ``env.reset()`` outside the loop)."""
        self.is_first.fill_(True)

    # ------------------------------------------------------------------ training
    def _apply_freeze(self, first_update_done: bool) -> None:
        mode = self.cfg.freeze_head_normalizers
        self.model.freeze_normalizers(mode == "start" or (mode == "first_update" and first_update_done))

    def update(self) -> dict[str, torch.Tensor]:
        """The world-model gradient steps due this iteration -> means of their loss terms (device tensors) and the
        counters ``updates`` / ``skipped`` / ``dropped_terminal``; {} when the model is frozen."""
        if self.trainer is None:
            return {}
        t, r = self.trainer, self.model.cfg.replay
        n = t.schedule.take()
        n = n if t.replay is not None and t.replay.ready(r.length + 1) else 0
        n = _fewest_on_any_rank(n, self.device)  # torchrun: every rank takes the same steps (each joins their all-reduces)
        out: dict[str, torch.Tensor] = {}
        if n:
            sums: dict[str, torch.Tensor] = {}
            counts: dict[str, int] = {}
            for _ in range(n):
                for k, v in t.train_step(t.replay.sample(r.batch, r.length)).items():
                    sums[k] = sums.get(k, 0.0) + v
                    counts[k] = counts.get(k, 0) + 1
                if t.updates > 0:  # "first_update": the first successful update fitted the normalisers
                    self._apply_freeze(first_update_done=True)
            out = {k: v / counts[k] for k, v in sums.items()}
        out["updates"] = torch.tensor(float(t.updates))
        out["skipped"] = torch.tensor(float(t.skipped))
        out["dropped_terminal"] = self.dropped_terminal.clone()
        return out

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        s = self.filter.state
        replay = self.trainer.replay if self.trainer is not None else None
        return {
            "filter": {"deter": s.deter.clone(), "stoch": s.stoch.clone(), "probs": s.probs.clone()},
            "prev_action": self.prev_action.clone(), "last_reward": self.last_reward.clone(),
            "is_first": self.is_first.clone(), "dropped_terminal": self.dropped_terminal.clone(),
            "trainer": self.trainer.state_dict() if self.trainer is not None else None,
            "model": self.model.state_dict() if self.trainer is None else None,  # (the trainer's state holds it)
            "replay": replay.state_dict() if replay is not None and self.cfg.save_replay else None,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        f = state["filter"]
        if tuple(f["deter"].shape[:1]) != (self.num_envs,):
            raise ValueError(f"OnlineWorldModel.load_state_dict: filter state for {f['deter'].shape[0]} envs, this run "
                             f"has {self.num_envs}")
        dev = self.device
        self.filter.state = RSSMState(f["deter"].to(dev).clone(), f["stoch"].to(dev).clone(), f["probs"].to(dev).clone())
        self.prev_action = state["prev_action"].to(dev).clone()
        self.last_reward = state["last_reward"].to(dev).clone()
        self.is_first = state["is_first"].to(dev).clone()
        self.dropped_terminal = state["dropped_terminal"].to(dev).clone()
        if self.trainer is not None:
            if state["trainer"] is None:
                raise ValueError("OnlineWorldModel.load_state_dict: the checkpoint's world model was frozen (no trainer "
                                 "state); this run trains it")
            self.trainer.load_state_dict(state["trainer"])
            if state["replay"] is not None and self.trainer.replay is not None:
                self.trainer.replay.load_state_dict(state["replay"])
        else:
            self.model.load_state_dict(state["trainer"]["model"] if state["model"] is None else state["model"])
        self._apply_freeze(first_update_done=self.trainer is not None and self.trainer.updates > 0)
