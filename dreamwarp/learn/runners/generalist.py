# SPDX-License-Identifier: MIT
"""Specialist teachers -> one generalist teacher (docs/training.md#generalist-distillation), on HoiEnv.

Each specialist was trained by ``train-teacher`` on one object (or subject). The generalist sees
every specialist's object at once through :class:`~dreamwarp.env.multi_object_env.MultiObjectEnv`
and is distilled with :class:`~dreamwarp.learn.algorithms.distillation.Distillation`: each env is supervised by
its own object's specialist (batched with vmap), beta-mixed rollouts, loss schedule ``dagger``
(pure imitation) or ``intermimic`` (the E.1 phases). The generalist reads the same privileged
``teacher`` observation, so its run folder is an ordinary teacher run: ``dreamwarp eval GEN/model_X.pt
--object NAME`` evaluates it on any of the objects.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

from dreamwarp.env.multi_object_env import MultiObjectEnv
from dreamwarp.learn.algorithms.distillation import (
    Distillation,
    DistillationConfig,
    TeacherEnsemble,
)
from dreamwarp.learn.runners.checkpoint import prepare_run_folder
from dreamwarp.learn.runners.on_policy import (
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.learn.runners.teacher import load_teacher, make_env, make_policy


def train_generalist(
    specialists: Sequence[str | Path],
    out: str | Path,
    *,
    iterations: int,
    device: str = "cpu",
    num_envs: int | None = None,
    schedule: str = "dagger",
    beta_start: int = 500,
    beta_decay: int = 5000,
    save_interval: int = 500,
    learning_rate: float | None = None,
    mini_epochs: int | None = None,
    overwrite: bool = False,
) -> OnPolicyRunner:
    """Distil the specialist checkpoints into one policy in ``out``; ``num_envs`` is per object. A folder that
    already holds a run is refused (``overwrite`` moves it aside to ``<out>.old-<UTC time>``)."""
    prepare_run_folder(out, overwrite=overwrite, write=False)  # refuse before the specialists load
    loaded = [load_teacher(p, device) for p in specialists]
    names = [cfg.object_name for _, cfg in loaded]
    if any(n is None for n in names) or len(set(names)) != len(names):
        raise ValueError(f"specialists must each name a different object, got {names}")
    base = loaded[0][1]
    nets = {cfg.network for _, cfg in loaded}
    if len(nets) != 1:
        raise ValueError("specialists must share one network configuration (one preset) to be batched")
    seed_everything(base.seed)
    envs = [make_env(dataclasses.replace(cfg, device=device), num_envs=num_envs or cfg.num_envs) for _, cfg in loaded]
    env = MultiObjectEnv(envs)
    run_cfg = dataclasses.replace(base, device=device, object_name=None, data=base.data, num_envs=env.num_envs,
                                  iterations=iterations, save_interval=save_interval)
    student = make_policy(run_cfg)
    ppo = dataclasses.replace(base.ppo, actor_group="teacher", learning_rate=learning_rate or base.ppo.learning_rate,
                              mini_epochs=mini_epochs or base.ppo.mini_epochs)
    dcfg = DistillationConfig(student_group="teacher", teacher_group="teacher", schedule=schedule, beta_start=beta_start,
                              beta_decay=beta_decay, ppo=ppo)
    alg = Distillation(student, TeacherEnsemble([p for p, _ in loaded]), dcfg, env.num_envs, env.device)
    prepare_run_folder(out, overwrite=overwrite)
    runner = OnPolicyRunner(env, alg, RunnerConfig(num_iterations=iterations, save_interval=save_interval, seed=base.seed, save_every_s=run_cfg.save_every_s,
                                                   progress_bar=os.environ.get("CI") is None), log_dir=out, run_config=run_cfg)
    runner.learn(iterations)
    return runner
