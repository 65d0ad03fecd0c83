# SPDX-License-Identifier: MIT
"""World-model training: the optimiser step, the periodic-update schedule during student training, and the
frozen-feature filter (:class:`WorldModelFilter`, re-exported from :mod:`dreamwarp.learn.world_model.filter`).

Online use (inside the student's loop; G.3)::

    trainer = WMTrainer(model, replay=SequenceReplay(N, cfg.replay.capacity, fields_for(cfg), device))
    filt = WorldModelFilter(model, N)
    each env step:   phi = filt.step(prop, image, prev_action, is_first); trainer.record(step_fields)
    each PPO epoch:  trainer.maybe_update()          # train_ratio x new env-steps of replayed sequence-steps

Offline use (``dreamwarp train-wm``): ``trainer.train_step(replay.sample(B, L))``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch

from dreamwarp.distributed import all_reduce_gradients, is_distributed
from dreamwarp.learn.world_model.filter import WorldModelFilter
from dreamwarp.learn.world_model.replay import SequenceReplay
from dreamwarp.models.world_model import WMLoss, WorldModel

__all__ = ["UpdateSchedule", "WMTrainer", "WorldModelFilter"]


class UpdateSchedule:
    """How many gradient steps are due: ``train_ratio`` replayed sequence-steps per env-step after a warm-up.

    Args:
        train_ratio: replayed sequence-steps (batch x length per update) per env-step; G.3's 2 updates of 8 x 16
            per PPO epoch of 16 x 1024 env-steps is 1/64.
        batch, length: the update's sequence batch.
        warmup_env_steps: no update before this many env-steps were recorded (G.3: 8192).
    """

    def __init__(self, train_ratio: float, batch: int, length: int, warmup_env_steps: int) -> None:
        if train_ratio < 0:
            raise ValueError(f"UpdateSchedule: train_ratio must be >= 0, got {train_ratio}")
        self.train_ratio = train_ratio
        self.seq_steps = batch * length
        self.warmup_env_steps = warmup_env_steps
        self.env_steps = 0
        self.credit = 0.0  # updates owed, fractional

    def observe(self, env_steps: int) -> None:
        """Account ``env_steps`` newly recorded env-steps (only those past the warm-up earn updates)."""
        before = self.env_steps
        self.env_steps += env_steps
        earning = self.env_steps - max(before, self.warmup_env_steps)
        if earning > 0:
            self.credit += earning * self.train_ratio / self.seq_steps

    def take(self) -> int:
        """The whole number of updates due now (and removes them from the credit)."""
        n = math.floor(self.credit + 1e-9)
        self.credit -= n
        return n

    def state_dict(self) -> dict[str, Any]:
        return {"env_steps": self.env_steps, "credit": self.credit}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.env_steps, self.credit = int(state["env_steps"]), float(state["credit"])


class WMTrainer:
    """Adam on the world model (G.1: lr 1e-4, eps 1e-8, global-norm clip 1000), one update per ``train_step``.

    Args:
        model: the world model (on its device).
        replay: the online replay (needed by ``record`` / ``maybe_update`` only).
        compile: torch.compile the loss (None = ``cfg.compile``).
    """

    def __init__(self, model: WorldModel, replay: SequenceReplay | None = None, compile: bool | None = None) -> None:
        cfg = model.cfg
        self.model, self.cfg, self.replay = model, cfg, replay
        o = cfg.optim
        self.opt = torch.optim.Adam(model.parameters(), lr=o.lr, eps=o.eps, weight_decay=o.weight_decay)
        r = cfg.replay
        self.schedule = UpdateSchedule(r.train_ratio, r.batch, r.length, r.warmup_env_steps)
        self.updates = 0  # gradient steps taken
        self.skipped = 0  # batches skipped for a non-finite loss or gradient (G.3)
        use_compile = cfg.compile if compile is None else compile
        # dynamic=False: a new batch shape recompiles instead of tracing symbolic shapes
        self._loss: Callable[[dict[str, torch.Tensor]], WMLoss] = (
            torch.compile(model.loss, dynamic=False) if use_compile else model.loss)
        self._sums: dict[str, torch.Tensor] = {}
        self._n = 0

    # ------------------------------------------------------------------------------------------- updates
    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One gradient step on a time-major batch [T, B]; returns the detached loss terms (device tensors; empty
        for a batch skipped before the loss).

        A batch holding non-finite values (G.3), or whose loss or gradient norm is not finite, is skipped before
        it can touch the target normalisers or the weights (two host syncs per update for these checks).
        """
        finite = torch.stack([torch.isfinite(v).all() for v in batch.values() if v.is_floating_point()]).all()
        if not _all_ranks(finite):  # torchrun: every rank skips together, or none does (no one waits in an all-reduce)
            self.skipped += 1
            return {}
        self.model.train()
        self.model.update_normalizers(batch)
        out = self._loss(batch)
        self.opt.zero_grad(set_to_none=True)
        out.loss.backward()
        all_reduce_gradients(self.model.parameters())  # torchrun: the mean gradient of all ranks (no-op otherwise)
        gnorm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.optim.grad_clip)
        terms = dict(out.terms)
        terms["grad_norm"] = gnorm.detach()
        if not _all_ranks(torch.isfinite(out.loss.detach()) & torch.isfinite(gnorm)):
            self.opt.zero_grad(set_to_none=True)
            self.skipped += 1
            return terms
        self.opt.step()
        self.updates += 1
        for k, v in terms.items():
            self._sums[k] = self._sums.get(k, 0.0) + v
        self._n += 1
        return terms

    def record(self, step: dict[str, torch.Tensor], mask: torch.Tensor | None = None) -> None:
        """Append one record per env to the replay; a full (unmasked) add counts N env-steps for the schedule."""
        if self.replay is None:
            raise RuntimeError("WMTrainer.record needs a replay (WMTrainer(model, replay=...))")
        self.replay.add(step, mask)
        if mask is None:
            self.schedule.observe(self.replay.num_envs)

    def maybe_update(self) -> int:
        """Run the updates due (after the warm-up and once the replay holds length + 1 steps per env, G.3)."""
        if self.replay is None:
            raise RuntimeError("WMTrainer.maybe_update needs a replay")
        r = self.cfg.replay
        n = self.schedule.take()
        if n == 0 or not self.replay.ready(r.length + 1):
            return 0
        for _ in range(n):
            self.train_step(self.replay.sample(r.batch, r.length))
        return n

    def pop_metrics(self) -> dict[str, float]:
        """Means of the loss terms since the last call (host floats; one sync), plus counters."""
        out = {k: float(v) / self._n for k, v in self._sums.items()} if self._n else {}
        out.update(updates=float(self.updates), skipped=float(self.skipped))
        self._sums, self._n = {}, 0
        return out

    # ------------------------------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict[str, Any]:
        return {"model": self.model.state_dict(), "optim": self.opt.state_dict(), "updates": self.updates,
                "skipped": self.skipped, "schedule": self.schedule.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optim"])
        self.updates, self.skipped = int(state["updates"]), int(state["skipped"])
        self.schedule.load_state_dict(state["schedule"])


def _all_ranks(flag: torch.Tensor) -> bool:
    """``flag`` (a 0-d bool tensor) holds on every rank (a MIN all-reduce under torchrun); one host read."""
    if is_distributed():
        f = flag.to(torch.float32).reshape(1)
        torch.distributed.all_reduce(f, op=torch.distributed.ReduceOp.MIN)
        return bool(f.item() > 0.5)
    return bool(flag)
