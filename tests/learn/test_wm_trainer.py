# SPDX-License-Identifier: MIT
"""Update schedule (G.3 cadence), online record/update loop, non-finite skip, and the frozen-feature filter."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
from dreamwarp.learn.world_model.replay import SequenceReplay
from dreamwarp.learn.world_model.trainer import (
    UpdateSchedule,
    WMTrainer,
    WorldModelFilter,
)
from dreamwarp.models.wm_batch import fields_for
from dreamwarp.models.wm_config import preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_schedule_reproduces_two_updates_per_ppo_epoch():
    r = preset("default").replay
    s = UpdateSchedule(r.train_ratio, r.batch, r.length, r.warmup_env_steps)
    got = []
    for epoch in range(4):  # PPO epoch = 16 steps x 1024 envs (G.3)
        for _ in range(16):
            s.observe(1024)
        got.append(s.take())
    # warm-up 8192 env-steps eats half of the first epoch -> 1 update, then 2 per epoch
    assert got == [1, 2, 2, 2]
    s2 = UpdateSchedule(0.5, 2, 4, 0)
    s2.observe(3)
    assert s2.take() == 0 and s2.credit == pytest.approx(3 * 0.5 / 8)
    s2.observe(13)
    assert s2.take() == 1  # 16 env-steps x 0.5 = 8 replayed = one 2 x 4 batch


def _online_setup(num_envs: int = 3):
    torch.manual_seed(0)
    cfg = preset("tiny")
    model = WorldModel(cfg)
    replay = SequenceReplay(num_envs, cfg.replay.capacity, fields_for(cfg))
    data = synthetic_sequences(30, num_envs, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim,
                               episode_len=12)
    return cfg, model, replay, data


def test_online_loop_waits_for_warmup_and_length_then_trains():
    cfg, model, replay, data = _online_setup()
    cfg.replay.train_ratio = 4 * 8 / 3  # one 4 x 8 update per env step of 3 envs
    trainer = WMTrainer(model, replay=replay)
    params = {k: v.detach().clone() for k, v in model.named_parameters()}
    batches = []
    step = trainer.train_step

    def spy(batch):  # the batch each update trains on
        batches.append({k: v.clone() for k, v in batch.items()})
        return step(batch)

    trainer.train_step = spy
    done = []
    for t in range(12):
        trainer.record({k: v[t] for k, v in data.items()})
        done.append(trainer.maybe_update())
    # warm-up is 16 env-steps (tiny preset): steps 0-5 earn nothing; the replay needs length + 1 = 9 records
    assert done[:8] == [0] * 8 and done[8:] == [1, 1, 1, 1]
    assert trainer.updates == 4
    # each update trains on a [length 8, batch 4] window of what was recorded (test_world_model: it learns)
    for b in batches:
        assert b["prop"].shape == (cfg.replay.length, cfg.replay.batch, cfg.prop_dim)
        rows = b["prop"].reshape(-1, cfg.prop_dim)
        assert all(bool((data["prop"].reshape(-1, cfg.prop_dim) == r).all(-1).any()) for r in rows)
    # the target normalisers saw exactly the 4 x 32 trained samples; every part of the model was updated
    assert float(model.heads.norms["obj_state"].count) == 4 * cfg.replay.length * cfg.replay.batch
    for part in ("encoder", "rssm", "decoder", "heads"):
        assert any(not torch.equal(params[k], v) for k, v in model.named_parameters() if k.startswith(part)), part
    m = trainer.pop_metrics()
    assert m["updates"] == 4 and "loss" in m and "kl_dyn" in m


def test_non_finite_batch_is_skipped():
    cfg, model, replay, data = _online_setup()
    trainer = WMTrainer(model)
    batch = {k: v[:8] for k, v in data.items()}
    batch["prop"] = batch["prop"].clone()
    batch["prop"][3, 1, 0] = float("nan")
    before = {k: v.clone() for k, v in model.state_dict().items()}
    assert trainer.train_step(batch) == {}
    assert trainer.skipped == 1 and trainer.updates == 0
    # neither the weights nor the target normalisers saw the NaN
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
    # a finite batch whose loss overflows is skipped after the backward pass
    big = {k: v[:8] for k, v in data.items()}
    big["image"] = torch.full_like(big["image"], 3e38)  # finite input, infinite image loss
    trainer.train_step(big)
    assert trainer.skipped == 2 and trainer.updates == 0


def test_filter_step_by_step_equals_sequence_observe():
    cfg, model, _, data = _online_setup(num_envs=4)
    post, _ = model.observe(data, sample=False)
    phi_seq = model.features(post)
    filt = WorldModelFilter(model, 4, sample=False)
    assert filt.feature_dim == model.feature_dim
    for t in range(data["is_first"].shape[0]):
        phi = filt.step(data["prop"][t], data["image"][t], data["prev_action"][t], data["is_first"][t])
        assert not phi.requires_grad
        assert torch.allclose(phi, phi_seq[t], atol=1e-5), t
        assert torch.allclose(filt.latent.deter, post.deter[t], atol=1e-5)
    assert filt.predictions["obj_state"].shape == (4, 13)


def test_filter_checks_its_inputs_and_samples_by_default():
    cfg, model, _, data = _online_setup(num_envs=2)
    filt = WorldModelFilter(model, 2)
    assert filt.sample is True  # G.3: the posterior is sampled online
    with pytest.raises(ValueError, match="expected 2 envs"):
        filt.step(data["prop"][0, :1], data["image"][0, :1], data["prev_action"][0, :1], data["is_first"][0, :1])
    with pytest.raises(ValueError, match="bool"):
        filt.step(data["prop"][0], data["image"][0], data["prev_action"][0], data["is_first"][0].float())
