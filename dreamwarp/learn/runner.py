# SPDX-License-Identifier: MIT
"""On-policy training loop: collect ``horizon`` steps, update, log, checkpoint, resume.

The environment is any vectorised env with this interface (:class:`VecEnv`):

* ``reset() -> obs`` - a dict of observation groups, each [N, D] on the env's device;
* ``step(actions [N, A]) -> (obs, reward [N], terminated [N] bool, truncated [N] bool, info)``,
  where ended envs are already reset in ``obs`` and ``info["final_obs"]`` holds full-size [N, D]
  groups whose rows of the ended envs are their terminal observations (used to bootstrap
  truncations); ``info["reward_terms"]`` (optional) maps term names to [N] values;
* optional ``state_dict()`` / ``load_state_dict()`` so a resumed run continues bit for bit.

The algorithm (:class:`dreamwarp.learn.ppo.PPO`, :class:`dreamwarp.learn.distillation.Distillation`)
chooses which observation groups it reads through its own config. Statistics stay on the device
during a rollout; one host transfer per iteration feeds TensorBoard and the tqdm bar.
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm import tqdm

from dreamwarp.learn.checkpoint import (
    checkpoint_path,
    config_to_dict,
    latest_checkpoint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    save_config,
    set_rng_state,
)

log = logging.getLogger(__name__)


class VecEnv(Protocol):
    num_envs: int
    device: torch.device

    def reset(self) -> dict[str, torch.Tensor]: ...

    def step(
        self, actions: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]: ...


class Algorithm(Protocol):
    iteration: int
    horizon: int

    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor: ...

    def process_env_step(self, next_obs, reward, terminated, truncated, info) -> None: ...

    def compute_returns(self, last_obs: Mapping[str, torch.Tensor]) -> None: ...

    def update(self) -> dict[str, torch.Tensor]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: Mapping[str, Any]) -> None: ...

    def train_mode(self) -> None: ...

    def eval_mode(self) -> None: ...

    def seed(self, seed: int) -> None: ...


@dataclass(frozen=True)
class RunnerConfig:
    """Loop settings; defaults from InterMimic ``train/rlg/omomo.yaml`` where it has them."""

    num_iterations: int = 100_000  # max_epochs
    save_interval: int = 500  # save_frequency
    seed: int = 0
    clip_actions: float | None = 1.0  # actions clamped to +-1 before the env (docs/task.md#actions)
    progress_bar: bool = True
    tensorboard: bool = True
    deterministic: bool = False  # torch.use_deterministic_algorithms
    time_limit_s: float | None = None  # stop (and save) after the iteration that passes this wall time


def seed_everything(seed: int, deterministic: bool = False) -> None:
    """Seed Python, NumPy and torch (all devices). Call it before building networks (their initial
    weights come from the global RNG); the runner calls it again when it starts."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if deterministic:
        torch.use_deterministic_algorithms(True)


class OnPolicyRunner:
    """Runs ``algorithm`` on ``env``; ``learn()`` trains until ``cfg.num_iterations`` iterations in total."""

    def __init__(
        self,
        env: VecEnv,
        algorithm: Algorithm,
        cfg: RunnerConfig = RunnerConfig(),
        log_dir: str | Path | None = None,
        run_config: Any = None,
    ) -> None:
        self.env, self.alg, self.cfg = env, algorithm, cfg
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.run_config = run_config
        self.device = torch.device(env.device)
        seed_everything(cfg.seed, cfg.deterministic)
        self.alg.seed(cfg.seed)
        n = env.num_envs
        self.obs: dict[str, torch.Tensor] | None = None
        self.ep_return = torch.zeros(n, device=self.device)
        self.ep_length = torch.zeros(n, device=self.device)
        self._writer = None
        self.history: list[dict[str, float]] = []

    @property
    def iteration(self) -> int:
        return self.alg.iteration

    # ------------------------------------------------------------------ loop
    def learn(self, num_iterations: int | None = None) -> list[dict[str, float]]:
        """Train until ``num_iterations`` (default ``cfg.num_iterations``) total; returns per-iteration stats."""
        target = self.cfg.num_iterations if num_iterations is None else num_iterations
        if self.log_dir is not None and self.run_config is not None:
            save_config(self.log_dir, self.run_config)
        if self.obs is None:
            self.obs = self.env.reset()
        bar = tqdm(total=target, initial=self.iteration, unit="it", disable=not self.cfg.progress_bar, dynamic_ncols=True)
        t_start = time.perf_counter()
        try:
            while self.iteration < target:
                stats = self._one_iteration()
                self.history.append(stats)
                self._log(stats)
                bar.update(1)
                if "episode/return" in stats:
                    bar.set_postfix(ret=f"{stats['episode/return']:.3g}", sps=f"{stats['perf/steps_per_s']:.0f}")
                out_of_time = self._out_of_time(t_start)
                if self.log_dir is not None and (self.iteration % self.cfg.save_interval == 0 or self.iteration == target or out_of_time):
                    self.save(checkpoint_path(self.log_dir, self.iteration))
                if out_of_time:
                    log.info("time limit of %.0f s reached at iteration %d: stopped", self.cfg.time_limit_s, self.iteration)
                    break
        finally:
            bar.close()
            if self._writer is not None:
                self._writer.flush()
        return self.history

    def _out_of_time(self, t_start: float) -> bool:
        """Whether the time limit has passed; under torchrun every rank follows rank 0 (one small broadcast per iteration)."""
        if self.cfg.time_limit_s is None:
            return False
        late = time.perf_counter() - t_start > self.cfg.time_limit_s
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            flag = torch.tensor([float(late)], device=self.device)
            torch.distributed.broadcast(flag, src=0)
            late = bool(flag.item())
        return late

    def _one_iteration(self) -> dict[str, float]:
        dev, n, horizon = self.device, self.env.num_envs, self.alg.horizon
        ret_sum = torch.zeros((), device=dev)
        len_sum = torch.zeros((), device=dev)
        ended = torch.zeros((), device=dev)
        term_count = torch.zeros((), device=dev)
        trunc_count = torch.zeros((), device=dev)
        reward_sum = torch.zeros((), device=dev)
        terms: dict[str, torch.Tensor] = {}
        t0 = time.perf_counter()
        self.alg.eval_mode()
        with torch.no_grad():
            obs = self.obs
            for _ in range(horizon):
                actions = self.alg.act(obs)
                env_actions = actions.clamp(-self.cfg.clip_actions, self.cfg.clip_actions) if self.cfg.clip_actions else actions
                obs, reward, terminated, truncated, info = self.env.step(env_actions)
                self.alg.process_env_step(obs, reward, terminated, truncated, info)
                done = terminated | truncated
                self.ep_return += reward
                self.ep_length += 1
                ret_sum += (self.ep_return * done).sum()
                len_sum += (self.ep_length * done).sum()
                ended += done.sum()
                term_count += terminated.sum()
                trunc_count += truncated.sum()
                reward_sum += reward.sum()
                self.ep_return *= ~done
                self.ep_length *= ~done
                for k, v in info.get("reward_terms", {}).items():
                    terms[k] = terms.get(k, torch.zeros((), device=dev)) + v.float().mean()
            self.obs = obs
            self.alg.compute_returns(obs)
        t1 = time.perf_counter()
        self.alg.train_mode()
        losses = self.alg.update()
        self.alg.eval_mode()
        t2 = time.perf_counter()

        names = ["ret", "len", "ended", "term", "trunc", "reward"] + [f"loss/{k}" for k in losses] + [f"reward_terms/{k}" for k in terms]
        values = [ret_sum, len_sum, ended, term_count, trunc_count, reward_sum]
        values += [v.detach().float().reshape(()).to(dev) for v in losses.values()]
        values += [v / horizon for v in terms.values()]
        host = dict(zip(names, torch.stack(values).tolist()))  # the one host transfer of the iteration
        steps = horizon * n
        out = {k: v for k, v in host.items() if "/" in k}
        out["reward/mean_step"] = host["reward"] / steps
        out["episode/terminated_frac"] = host["term"] / steps
        out["episode/truncated_frac"] = host["trunc"] / steps
        if host["ended"] > 0:
            out["episode/return"] = host["ret"] / host["ended"]
            out["episode/length"] = host["len"] / host["ended"]
        out["perf/steps_per_s"] = steps / max(t2 - t0, 1e-9)
        out["perf/collect_s"] = t1 - t0
        out["perf/update_s"] = t2 - t1
        return out

    def _log(self, stats: dict[str, float]) -> None:
        if self.log_dir is None or not self.cfg.tensorboard:
            return
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(self.log_dir))
        for k, v in stats.items():
            self._writer.add_scalar(k, v, self.iteration)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        """Atomic checkpoint: algorithm (model, optimiser, normaliser, iteration), RNGs, env and loop state."""
        env_state = self.env.state_dict() if hasattr(self.env, "state_dict") else None
        state = {
            "iteration": self.iteration,
            "algorithm": self.alg.state_dict(),
            "rng": rng_state(),
            "env": env_state,
            "runner": {"obs": self.obs, "ep_return": self.ep_return, "ep_length": self.ep_length},
            "config": config_to_dict(self.run_config) if self.run_config is not None else None,
        }
        return save_checkpoint(path, state)

    def load(self, path: str | Path) -> dict[str, Any]:
        """Restore a checkpoint written by :meth:`save` so training continues exactly."""
        state = load_checkpoint(path, map_location=self.device)
        self.alg.load_state_dict(state["algorithm"])
        set_rng_state(state["rng"])
        runner = state["runner"]
        if state["env"] is not None and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(state["env"])
            self.obs = runner["obs"]
            self.ep_return.copy_(runner["ep_return"])
            self.ep_length.copy_(runner["ep_length"])
        else:
            log.warning("checkpoint %s has no env state this env can load; episodes restart from reset()", path)
            self.obs = None
        return state

    def resume(self, path: str | Path) -> Path:
        """``--resume``: load ``path``, or the latest ``model_*.pt`` when ``path`` is a run folder."""
        path = Path(path)
        target = latest_checkpoint(path) if path.is_dir() else path
        if target is None:
            raise FileNotFoundError(f"no model_*.pt checkpoint in {path} to resume from")
        self.load(target)
        return target
