# SPDX-License-Identifier: MIT
"""The visual-modality switch (EncoderConfig.channels): a depth-only or segmentation-only world model ignores the
other channel in its features and its loss, reconstructs only its own, and the default sees both."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from dreamwarp.config_io import config_to_dict
from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
from dreamwarp.models.wm_config import WorldModelConfig, preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(channels, seed: int = 0) -> WorldModel:
    cfg = preset("tiny")
    cfg = dataclasses.replace(cfg, encoder=dataclasses.replace(cfg.encoder, channels=channels))
    torch.manual_seed(seed)
    return WorldModel(cfg)


def _batch(m: WorldModel) -> dict[str, torch.Tensor]:
    c = m.cfg
    return synthetic_sequences(6, 3, c.prop_dim, c.action_dim, c.image_shape, c.heads.obj_state_dim, c.heads.ig_dim,
                               episode_len=4, seed=1)


def _perturbed(batch: dict[str, torch.Tensor], channel: int) -> dict[str, torch.Tensor]:
    out = dict(batch)
    img = batch["image"].clone()
    img[..., channel, :, :] = torch.rand_like(img[..., channel, :, :])
    out["image"] = img
    return out


def _embed(m: WorldModel, b: dict[str, torch.Tensor]) -> torch.Tensor:
    return m.embed(b["prop"], b["image"], b["prev_action"])


@pytest.mark.parametrize("seen,ignored", [((0,), 1), ((1,), 0)])
def test_one_channel_world_model_ignores_the_other(seen, ignored):
    m = _model(seen)
    b = _batch(m)
    assert m.encoder.cnn.layers[0].in_channels == 1 and m.cfg.image_shape == (2, 16, 16)  # the env's image, one used
    other = _perturbed(b, ignored)
    assert torch.equal(_embed(m, b), _embed(m, other))  # features unchanged
    torch.manual_seed(3)
    la = m.loss(b).terms
    torch.manual_seed(3)
    lb = m.loss(other).terms
    assert torch.equal(la["image"], lb["image"]) and torch.equal(la["loss"], lb["loss"])
    assert not torch.allclose(_embed(m, b), _embed(m, _perturbed(b, seen[0])))  # its own channel matters
    # RecH reconstructs the seen channel only: its loss is the MSE against that channel, by hand
    torch.manual_seed(3)
    post, _ = m.observe(b)
    feat = m.rssm.features(post)
    pred = m.decoder.predict_image(feat)
    assert pred.shape == (6, 3, 1, 16, 16)
    ref = (pred - b["image"][..., list(seen), :, :].float()).square().flatten(-3).sum(-1)
    assert torch.allclose(m.decoder.losses(feat, b["prop"], b["image"])["image"], ref)


def test_default_sees_both_channels_and_the_switch_is_checked():
    m = _model(None)
    b = _batch(m)
    assert m.encoder.cnn.layers[0].in_channels == 2 and m.cfg.encoder.seen_channels == (0, 1)
    for ch in (0, 1):
        assert not torch.allclose(_embed(m, b), _embed(m, _perturbed(b, ch)))
    # the same weights with channels (0, 1) given explicitly: the same features as the default
    assert torch.equal(_embed(_model((0, 1)), b), _embed(m, b))
    for bad in [(2,), (), (0, 0), (-1,)]:
        with pytest.raises(ValueError, match="encoder.channels"):
            _model(bad)
    with pytest.raises(ValueError, match="3 channels"):
        _model((0,)).embed(b["prop"], torch.rand(6, 3, 3, 16, 16), b["prev_action"])
    cfg = _model([1]).cfg  # a list (JSON, dotted override) becomes the tuple
    assert cfg.encoder.channels == (1,)
    again = WorldModelConfig.from_dict(json.loads(json.dumps(config_to_dict(cfg))))
    assert again == cfg
