# SPDX-License-Identifier: MIT
"""The Dreamer baseline learns from its imagined-return objective (CPU, the point-mass toy).

A proprio-only world model (reward head only) and the imagination actor-critic are trained on 16 point-mass envs
(:class:`Dreamer` on :class:`OnPolicyRunner`): 20 iterations of 16 steps (5,120 env-steps), 16 gradient steps of
8 x 16 replayed sequences per iteration after a 256-env-step warm-up (train_ratio 8; 304 world-model and
actor-critic updates). Learning rates are raised for the CPU budget (world model 3e-3, actor and critic 1e-3; v1: 1e-4 / 3e-5);
every other actor-critic setting is v1's (horizon 15, gamma 0.997, lambda 0.95, return normalisation, entropy
3e-4, slow critic). The real return is the mean per-step reward exp(-|pos - goal|^2) of the actor's deterministic
mode through :class:`DreamerAdapter` (posterior mode: no random draw) on 64 held-out envs (another seed) for 64
steps, against the untrained agent (the same run's initial weights).

Measured for seeds 0, 1, 2 (``DREAMWARP_DREAMER_SEED``; the 2-core VM, one torch thread: about 980 s each under a
load of 8-16, 254 s for seed 0 under a load of ~3, which this test reproduced exactly; the same runs evaluated after
5, 10, 15 iterations gave 0.17-0.24, 0.19-0.40, 0.50-0.75):

======  ======================================
seed    reward per step trained / untrained
======  ======================================
0       0.712 / 0.257 (2.8x)
1       0.778 / 0.245 (3.2x)
2       0.721 / 0.201 (3.6x)
======  ======================================

The test asserts the trained reward above 2x the untrained one (measured >= 2.8x) and above 0.5 (>= 0.71).
"""

from __future__ import annotations

import copy
import os
import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.eval.policy_adapter import DreamerAdapter
from dreamwarp.learn.algorithms.imagination import ImaginationConfig
from dreamwarp.learn.runners.on_policy import (
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)

sys.path.insert(0, str(Path(__file__).parent))
from dreamer_helpers import point_mass_dreamer
from point_mass_env import PointMassEnv

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ITERATIONS = 20
HELD_OUT_SEED = 1000


@torch.no_grad()
def real_reward(alg, envs: int = 64, steps: int = 64) -> float:
    """Mean per-step reward of the actor's mode (filtered through the world model) on held-out point masses."""
    env = PointMassEnv(envs, seed=HELD_OUT_SEED)
    obs = env.reset()
    adapter = DreamerAdapter(alg.actor, alg.wm, groups=("teacher",), sample=False)  # posterior mode: no RNG draw
    adapter.reset(envs, 2, "cpu")
    total = 0.0
    for _ in range(steps):
        obs, r, te, tr, _ = env.step(adapter.act(obs))
        adapter.episode_start(te | tr)
        total += float(r.mean())
    return total / steps


def build(seed: int):
    """(Dreamer, runner) of a seed; the runner trains ITERATIONS iterations."""
    seed_everything(seed)
    alg = point_mass_dreamer(16, units=64, wm_lr=3e-3, imagination=ImaginationConfig(actor_lr=1e-3, critic_lr=1e-3),
                             capacity=256, batch=8, length=16, warmup_env_steps=256, train_ratio=8.0)
    runner = OnPolicyRunner(PointMassEnv(16, seed=seed), alg, RunnerConfig(num_iterations=ITERATIONS, seed=seed,
                                                                            progress_bar=False, stop_on_signals=False))
    return alg, runner


def run_seed(seed: int) -> dict[str, float]:
    alg, runner = build(seed)
    initial = copy.deepcopy(alg.state_dict())
    h = runner.learn()
    alg.eval_mode()
    trained = real_reward(alg)
    alg.load_state_dict(initial)
    untrained = real_reward(alg)
    return {"trained": trained, "untrained": untrained, "updates": h[-1]["loss/ac/updates"]}


@pytest.mark.slow
@pytest.mark.learning  # not in the default run: python -m pytest -m learning
@pytest.mark.timeout(3600)
def test_imagined_return_objective_improves_the_real_return():
    seed = int(os.environ.get("DREAMWARP_DREAMER_SEED", "0"))
    r = run_seed(seed)
    print(r)
    assert r["updates"] > 0
    assert r["trained"] > 2.0 * r["untrained"] and r["trained"] > 0.5, r
