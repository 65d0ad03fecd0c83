# SPDX-License-Identifier: MIT
"""On-policy training loop: collect ``horizon`` steps, update, log, checkpoint, resume.

The environment is any vectorised env with this interface (:class:`VecEnv`):

* ``reset() -> obs`` - a dict of observation groups, each [N, D] on the env's device;
* ``step(actions [N, A]) -> (obs, reward [N], terminated [N] bool, truncated [N] bool, info)``,
  where ended envs are already reset in ``obs`` and ``info["final_obs"]`` holds full-size [N, D]
  groups whose rows of the ended envs are their terminal observations (used to bootstrap
  truncations); ``info["reward_terms"]`` (optional) maps term names to [N] values;
* optional ``state_dict()`` / ``load_state_dict()`` so a resumed run continues bit for bit.

Checkpoints: every ``save_interval`` iterations, at the end, when the time limit passes, at least every
``save_every_s`` seconds (a time-based checkpoint is replaced by the next save, so they do not pile up),
and after the iteration during which SIGINT or SIGTERM arrived (a second signal stops at once); then
``learn()`` returns with ``interrupted`` naming the signal. A non-finite reward term, reward or loss
stops training with :class:`NonFiniteError` naming it and the iteration (nothing is saved from it).

An algorithm with a ``psi_eligible`` attribute ([N] bool, the student's: docs/student.md#reference-buffer-curriculum) gets it passed as
``env.step(actions, psi_eligible=...)`` every step, read after ``act`` (the roles of the running episodes), when the
env's ``step`` takes that keyword (HoiEnv, MultiObjectEnv); other envs are stepped as before.

The algorithm (:class:`dreamwarp.learn.algorithms.ppo.PPO`, :class:`dreamwarp.learn.algorithms.distillation.Distillation`)
chooses which observation groups it reads through its own config. Statistics stay on the device
during a rollout; one host transfer per iteration feeds the log (``metrics.jsonl`` and TensorBoard events
in ``log_dir``, :class:`~dreamwarp.learn.runners.metrics_sink.MetricsSink`) and the tqdm bar.
"""

from __future__ import annotations

import contextlib
import inspect
import logging
import math
import random
import signal
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm import tqdm

from dreamwarp.learn.runners.checkpoint import (
    CheckpointError,
    NoCheckpointError,
    checkpoint_path,
    config_to_dict,
    load_checkpoint,
    load_latest_good,
    require_keys,
    rng_state,
    save_checkpoint,
    save_config,
    set_rng_state,
)
from dreamwarp.learn.runners.metrics_sink import MetricsSink

log = logging.getLogger(__name__)

CHECKPOINT_KEYS = ("iteration", "algorithm", "rng", "env", "runner")  # what :meth:`OnPolicyRunner.save` writes
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class NonFiniteError(RuntimeError):
    """Training produced a NaN or infinite reward term, reward or loss; the message names it and the iteration."""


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
    tensorboard: bool = True  # TensorBoard events beside metrics.jsonl in log_dir (metrics.jsonl is always written there)
    deterministic: bool = False  # torch.use_deterministic_algorithms
    time_limit_s: float | None = None  # stop (and save) after the iteration that passes this wall time
    save_every_s: float | None = None  # also save when this much wall time passed since the last save
    stop_on_signals: bool = True  # SIGINT/SIGTERM: save after the current iteration and return (main thread only)
    # move the iteration's statistics to the host (the iteration's one host sync) and write them every log_every
    # iterations (and the last one before a stop or a save); the others are neither logged nor in history, and a
    # NaN reward is then caught at the next logged iteration. 1: every iteration (docs/architecture.md#logging)
    log_every: int = 1

    def __post_init__(self) -> None:
        if self.log_every < 1:
            raise ValueError(f"log_every must be >= 1, got {self.log_every}")


def _takes_keyword(fn: Any, name: str) -> bool:
    """Whether the callable ``fn`` accepts the keyword argument ``name`` (by name or through ``**kwargs``)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == name or p.kind is inspect.Parameter.VAR_KEYWORD for p in params)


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
        self._sink = MetricsSink(self.log_dir, tensorboard=cfg.tensorboard, step_key="iteration") if self.log_dir is not None else None
        self.history: list[dict[str, float]] = []
        self.interrupted: str | None = None  # name of the signal that stopped the last learn(), if one did
        self.last_saved: Path | None = None
        self._signal: int | None = None
        self._rolling: Path | None = None  # the last time-based checkpoint, replaced by the next save
        self._pass_psi = hasattr(algorithm, "psi_eligible") and _takes_keyword(env.step, "psi_eligible")

    @property
    def iteration(self) -> int:
        return self.alg.iteration

    # ------------------------------------------------------------------ loop
    def learn(self, num_iterations: int | None = None) -> list[dict[str, float]]:
        """Train until ``num_iterations`` (default ``cfg.num_iterations``) total; returns per-iteration stats.

        Returns early (after saving) when the time limit passes or a SIGINT/SIGTERM arrives
        (``self.interrupted`` then names the signal); raises :class:`NonFiniteError` on a NaN reward term."""
        target = self.cfg.num_iterations if num_iterations is None else num_iterations
        if self.log_dir is not None and self.run_config is not None:
            save_config(self.log_dir, self.run_config)
        if self.obs is None:
            self.obs = self.env.reset()
        self.interrupted, self._signal = None, None
        bar = tqdm(total=target, initial=self.iteration, unit="it", disable=not self.cfg.progress_bar, dynamic_ncols=True)
        t_start = t_saved = time.perf_counter()
        try:
            with self._stop_on_signals():
                while self.iteration < target:
                    pending = self._one_iteration()
                    bar.update(1)
                    out_of_time, signalled = self._should_stop(t_start)
                    stop = out_of_time or signalled
                    on_interval = self.iteration % self.cfg.save_interval == 0 or self.iteration == target
                    on_clock = self.cfg.save_every_s is not None and time.perf_counter() - t_saved >= self.cfg.save_every_s
                    if self.iteration % self.cfg.log_every == 0 or self.iteration == target or stop or on_interval or on_clock:
                        stats = self._to_host(pending)
                        self.history.append(stats)
                        self._log(stats)
                        if "episode/return" in stats:
                            bar.set_postfix(ret=f"{stats['episode/return']:.3g}", sps=f"{stats['perf/steps_per_s']:.0f}")
                    if self.log_dir is not None and (on_interval or stop or on_clock):
                        self._save_checkpoint(rolling=not (on_interval or stop))
                        t_saved = time.perf_counter()
                    if out_of_time:
                        log.info("time limit of %.0f s reached at iteration %d: stopped", self.cfg.time_limit_s, self.iteration)
                        break
                    if signalled and self.iteration < target:  # (a signal in the last iteration: the run is complete)
                        self.interrupted = signal.Signals(self._signal).name if self._signal is not None else "signal"
                        where = f"; saved {self.last_saved}" if self.log_dir is not None else ""
                        log.warning("%s: stopped after iteration %d%s", self.interrupted, self.iteration, where)
                        break
        finally:
            bar.close()
            if self._sink is not None:
                self._sink.close()
        return self.history

    def _save_checkpoint(self, rolling: bool) -> Path:
        """Save ``model_<iteration>.pt``; a time-based (``rolling``) one replaces the previous time-based one."""
        path = self.save(checkpoint_path(self.log_dir, self.iteration))
        previous, self._rolling = self._rolling, (path if rolling else None)
        if previous is not None and previous != path and previous.exists():
            previous.unlink()
            log.info("removed the time-based checkpoint %s (superseded by %s)", previous.name, path.name)
        self.last_saved = path
        return path

    @contextlib.contextmanager
    def _stop_on_signals(self) -> Iterator[None]:
        """SIGINT/SIGTERM set a flag read after each iteration; a second one gets the previous handler's behaviour."""
        if not self.cfg.stop_on_signals or threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS}

        def handler(signum: int, frame: Any) -> None:
            self._signal = signum
            for s, h in previous.items():
                signal.signal(s, h)  # a second signal acts at once
            log.warning("%s received: finishing iteration %d, then saving and stopping (send it again to stop at once)",
                        signal.Signals(signum).name, self.iteration + 1)

        for s in _STOP_SIGNALS:
            signal.signal(s, handler)
        try:
            yield
        finally:
            for s, h in previous.items():
                signal.signal(s, h)

    def _should_stop(self, t_start: float) -> tuple[bool, bool]:
        """(time limit passed, stop signal received); under torchrun any rank's flag stops every rank at the
        same iteration (one small all-reduce per iteration, only when a time limit or signals are in use)."""
        late = self.cfg.time_limit_s is not None and time.perf_counter() - t_start > self.cfg.time_limit_s
        signalled = self._signal is not None
        if (self.cfg.time_limit_s is not None or self.cfg.stop_on_signals) and (
                torch.distributed.is_available() and torch.distributed.is_initialized()):
            flags = torch.tensor([float(late), float(signalled)], device=self.device)
            torch.distributed.all_reduce(flags, op=torch.distributed.ReduceOp.MAX)
            late, signalled = bool(flags[0].item()), bool(flags[1].item())
        return late, signalled

    def _one_iteration(self) -> tuple[list[str], torch.Tensor, int, tuple[float, float, float]]:
        """Collect and update once; the statistics stay on the device: (names, values [S], steps, (t0, t1, t2)) for
        :meth:`_to_host`."""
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
                if self._pass_psi:  # only the algorithm's eligible (student-driven) episodes update the PSI slots
                    obs, reward, terminated, truncated, info = self.env.step(env_actions, psi_eligible=self.alg.psi_eligible)
                else:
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
        return names, torch.stack(values), horizon * n, (t0, t1, t2)

    def _to_host(self, pending: tuple[list[str], torch.Tensor, int, tuple[float, float, float]]) -> dict[str, float]:
        """The statistics of one :meth:`_one_iteration` on the host (the one host transfer of a logged iteration)."""
        names, values, steps, (t0, t1, t2) = pending
        host = dict(zip(names, values.tolist()))
        self._check_finite(host)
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

    def _check_finite(self, host: dict[str, float]) -> None:
        """NonFiniteError naming the non-finite reward terms (else reward, else losses) of this iteration."""
        bad = [k for k, v in host.items() if not math.isfinite(v)]
        if not bad:
            return
        terms = [k.split("/", 1)[1] for k in bad if k.startswith("reward_terms/")]
        if terms:
            what = f"reward term{'s' if len(terms) > 1 else ''} {', '.join(terms)} {'are' if len(terms) > 1 else 'is'}"
        elif "reward" in bad or "ret" in bad:
            what = "the reward is"
        else:
            what = ", ".join(bad) + (" are" if len(bad) > 1 else " is")
        saved = f"; the last checkpoint is {self.last_saved}" if self.last_saved is not None else ""
        raise NonFiniteError(f"training stopped in iteration {self.iteration}: {what} NaN or infinite (mean over the "
                             f"iteration's steps; check the clips and the simulation){saved}")

    def _log(self, stats: dict[str, float]) -> None:
        if self._sink is not None:
            self._sink.log(self.iteration, stats)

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

    def load(self, path: str | Path, state: dict[str, Any] | None = None, *, restore_env: bool = True) -> dict[str, Any]:
        """Restore a checkpoint written by :meth:`save` (read from ``path`` unless its ``state`` is given) so
        training continues exactly. ``restore_env=False`` (torchrun ranks > 0, whose own env state is
        not saved) keeps this process's env and RNG streams and starts its episodes from reset()."""
        if state is None:
            state = load_checkpoint(path, map_location=self.device)
        require_keys(state, path, *CHECKPOINT_KEYS)
        try:
            self.alg.load_state_dict(state["algorithm"])
        except (KeyError, RuntimeError, ValueError) as e:
            from dreamwarp.errors import one_line

            raise CheckpointError(f"{path}: does not fit this run's algorithm and network ({type(e).__name__}: "
                                  f"{one_line(e)})") from e
        runner = state["runner"]
        if restore_env and state["env"] is not None and hasattr(self.env, "load_state_dict"):
            set_rng_state(state["rng"])
            self.env.load_state_dict(state["env"])
            self.obs = runner["obs"]
            self.ep_return.copy_(runner["ep_return"])
            self.ep_length.copy_(runner["ep_length"])
        else:
            if restore_env:
                log.warning("checkpoint %s has no env state this env can load; episodes restart from reset()", path)
                set_rng_state(state["rng"])
            self.obs = None
        if self._sink is not None:  # metrics logged after this checkpoint are logged again by the resumed run
            self._sink.drop_after(int(state["iteration"]))
        return state

    def resume(self, path: str | Path) -> Path:
        """``--resume``: load ``path``, or the newest good ``model_*.pt`` when ``path`` is a run folder (a corrupt
        newest one is moved aside with a warning, see :func:`~dreamwarp.learn.runners.checkpoint.load_latest_good`)."""
        path = Path(path)
        if path.is_dir():
            found = load_latest_good(path, self.device, CHECKPOINT_KEYS)
            if found is None:
                raise NoCheckpointError(f"no model_*.pt checkpoint in {path} to resume from")
            target, state = found
        else:
            target, state = path, None
        self.load(target, state)
        return target
