# SPDX-License-Identifier: MIT
"""Named teacher training presets: environment size, PPO and network settings.

``gpu`` is the InterMimic teacher (docs/training.md#presets: 4096 envs, horizon 32, minibatch 16384,
6 mini-epochs, lr 2e-5, [1024, 1024, 512] MLPs, fixed log-std -2.9). ``gpu-1k`` is the same recipe
at 1024 envs (DreamMimic's env count, E.2). ``tiny`` runs on a laptop CPU in minutes on the embedded
default data: 32 envs, small networks, minibatches of 256, lr 3e-4 and the actor's last layer
initialised 100x smaller (the policy starts at actions ~ 0) so that learning is visible within
20k environment steps (BENCHMARKS.md: lr 5e-5 learnt 3x slower, 1e-3 collapsed); its numbers are
not comparable with the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from dreamwarp.learn.algorithms.ppo import PPOConfig
from dreamwarp.models.actor_critic import ActorCriticConfig


@dataclass(frozen=True)
class TeacherPreset:
    """One preset; every field can be overridden from the command line."""

    num_envs: int
    iterations: int
    save_interval: int
    ppo: PPOConfig = field(default_factory=PPOConfig)
    network: ActorCriticConfig = field(default_factory=ActorCriticConfig)
    compile: bool = False  # torch.compile the env's task terms (HoiEnvConfig.compile): on for the GPU presets
    # also save when this many seconds passed since the last save (a killed job loses at most this much);
    # the time-based checkpoint is replaced by the next save
    save_every_s: float | None = None


PRESETS: dict[str, TeacherPreset] = {
    "tiny": TeacherPreset(
        num_envs=32,
        iterations=20,
        save_interval=10,
        ppo=PPOConfig(horizon=32, minibatch_size=256, mini_epochs=4, learning_rate=3e-4),
        network=ActorCriticConfig(actor_hidden=(128, 128), critic_hidden=(128, 128), actor_output_gain=0.01),
    ),
    # save_interval 500 as D.7's save_frequency; the 10-minute clock bounds the work a killed cluster job loses
    "gpu-1k": TeacherPreset(num_envs=1024, iterations=20_000, save_interval=500, ppo=PPOConfig(minibatch_size=8192), compile=True,
                            save_every_s=600.0),
    "gpu": TeacherPreset(num_envs=4096, iterations=100_000, save_interval=500, compile=True, save_every_s=600.0),  # D.7: max_epochs 100,000
}


def get_preset(name: str, **overrides: object) -> TeacherPreset:
    """A preset by name with top-level fields replaced (``num_envs=..., iterations=...``)."""
    if name not in PRESETS:
        raise KeyError(f"unknown teacher preset {name!r}; choose one of {', '.join(PRESETS)}")
    p = PRESETS[name]
    return replace(p, **{k: v for k, v in overrides.items() if v is not None})
