# SPDX-License-Identifier: MIT
"""Small Dreamer set-ups for the tests (not part of the package): a proprio-only world model with the reward head
only, for the point-mass env (6-D observation "teacher", 2 actions)."""

from __future__ import annotations

import dataclasses

from dreamwarp.learn.algorithms.dreamer import Dreamer, DreamerConfig
from dreamwarp.learn.algorithms.imagination import ImaginationConfig
from dreamwarp.models.dreamer_actor_critic import DreamerNetConfig
from dreamwarp.models.wm_config import RSSMConfig, WorldModelConfig, preset
from dreamwarp.models.world_model import WorldModel


def point_mass_wm_config(units: int = 32, **replay) -> WorldModelConfig:
    wc = preset("tiny", prop_dim=6, action_dim=2)
    return dataclasses.replace(
        wc, rssm=RSSMConfig(deter=units, hidden=units, stoch=8, classes=8),
        encoder=dataclasses.replace(wc.encoder, use_image=False, mlp_units=units),
        decoder=dataclasses.replace(wc.decoder, image=False, mlp_units=units),
        heads=dataclasses.replace(wc.heads, units=units, reward_layers=2, privileged=False, contact=False,
                                  obj_state=False),
        replay=dataclasses.replace(wc.replay, **{"capacity": 64, "batch": 4, "length": 8, "warmup_env_steps": 0,
                                                 "train_ratio": 1.0, **replay}))


def point_mass_dreamer(num_envs: int = 4, units: int = 32, wm_lr: float | None = None,
                       imagination: ImaginationConfig | None = None, **replay) -> Dreamer:
    wc = point_mass_wm_config(units, **replay)
    if wm_lr is not None:
        wc = dataclasses.replace(wc, optim=dataclasses.replace(wc.optim, lr=wm_lr))
    cfg = DreamerConfig(horizon=16, prop_groups=("teacher",), imagination=imagination or ImaginationConfig(),
                        nets=DreamerNetConfig(actor_units=units, critic_units=units, cont_units=units))
    return Dreamer(WorldModel(wc), cfg, num_envs)
