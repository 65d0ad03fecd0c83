# SPDX-License-Identifier: MIT
"""The learning tier's trained tiny teacher: one PPO run on HoiEnv (embedded box clips), trained once per pytest
session and shared by tests/learn/test_teacher_learning.py (does it beat zero actions?) and
tests/learn/test_student_learning.py (the teacher the student distils from: it moves, and it beats zero actions).

Under pytest-xdist (``-n auto``) the workers share the session's temporary root: the first worker that asks trains
the teacher under a file lock, the others wait for it and read the same run folder.

Every setting the tests depend on is written out here (not the ``tiny`` preset's, which may move): 32 envs x
32 steps x ``ITERATIONS`` iterations, PPO minibatches of 256, 4 mini-epochs, lr 3e-4, [128, 128] MLPs with the
actor's last layer x0.01, hybrid reference-state initialisation with probability 0.1.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from filelock import FileLock

from dreamwarp.learn.algorithms.ppo import PPOConfig
from dreamwarp.learn.runners.teacher import TeacherRunConfig, train_teacher
from dreamwarp.models.actor_critic import ActorCriticConfig
from dreamwarp.tasks.reference_init import ReferenceInitConfig

ITERATIONS = 20  # 20,480 env-steps (test_teacher_learning.py's docstring: the gains measured after it; after
# 10 the teacher's held-out return was 0.89x its constant mean action's, after 20 1.91x: test_student_learning.py)
SEED = 0


def learned_teacher_config(seed: int = SEED, iterations: int = ITERATIONS) -> TeacherRunConfig:
    """The learning tier's teacher run, every setting explicit."""
    return TeacherRunConfig(
        preset="tiny", object_name="box", num_envs=32, iterations=iterations, save_interval=iterations, seed=seed,
        ppo=PPOConfig(horizon=32, minibatch_size=256, mini_epochs=4, learning_rate=3e-4),
        network=ActorCriticConfig(actor_hidden=(128, 128), critic_hidden=(128, 128), actor_output_gain=0.01),
        init=ReferenceInitConfig(mode="hybrid", hybrid_init_prob=0.1, psi=3, student_only=False))


def shared_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's temporary root, the same folder for every pytest-xdist worker of this session."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def learned_teacher_run(tmp_path_factory) -> Path:
    """The run folder of :func:`learned_teacher_config` (``model_<ITERATIONS>.pt`` + ``config.json``), trained once
    per session (across xdist workers); read it, never write into it."""
    root = shared_root(tmp_path_factory)
    out = root / "learned_teacher"
    done = root / "learned_teacher.done"
    with FileLock(str(root / "learned_teacher.lock")):
        if not done.is_file():
            threads = torch.get_num_threads()
            torch.set_num_threads(1)  # tiny networks: one thread is faster (and as measured)
            try:
                train_teacher(learned_teacher_config(), out, overwrite=True)
            finally:
                torch.set_num_threads(threads)
            done.write_text("trained\n")
    return out
