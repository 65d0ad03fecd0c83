# SPDX-License-Identifier: MIT
"""World model: sizes at DreamMimic's preset, loss terms, features and their ablations, overfitting a fixed batch."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
from dreamwarp.learn.world_model.trainer import WMTrainer
from dreamwarp.models.distributions import symlog
from dreamwarp.models.heads import head_targets
from dreamwarp.models.wm_config import FeatureConfig, WorldModelConfig, preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def batch_for(cfg: WorldModelConfig, T: int = 8, B: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    return synthetic_sequences(T, B, cfg.prop_dim, cfg.action_dim, cfg.image_shape, cfg.heads.obj_state_dim,
                               cfg.heads.ig_dim, episode_len=5, seed=seed)


def test_default_preset_has_dreammimic_sizes():
    cfg = preset("default")
    m = WorldModel(cfg)
    assert m.encoder.cnn.out_dim == 4 * 4 * 64 and m.encoder.out_dim == 1280  # G.2 embed 1280
    assert cfg.feat_dim == 32 * 8 + 128 == 384  # G.1
    assert cfg.heads.privileged_dim == 170  # not the truncated 164
    assert m.feature_dim == 128 + 1 + 170 + 1 + 13
    assert [c.out_channels for c in m.encoder.cnn.layers if isinstance(c, torch.nn.Conv2d)] == [16, 32, 64]
    img = m.decoder.predict_image(torch.zeros(2, 384))
    assert img.shape == (2, 2, 32, 32)
    s = m.feature_slices()
    assert s["latent"] == slice(0, 128) and s["privileged"] == slice(129, 299) and s["obj_state"] == slice(300, 313)


def test_loss_terms_sum_to_total_and_match_direct_computation():
    torch.manual_seed(0)
    cfg = preset("tiny")
    cfg.loss.prop, cfg.loss.privileged = 2.0, 0.5
    m = WorldModel(cfg)
    batch = batch_for(cfg)
    m.update_normalizers(batch)
    torch.manual_seed(1)
    out = m.loss(batch)
    t = out.terms
    parts = ["image", "prop", "reward", "privileged", "contact", "obj_state"]
    total = 0.5 * t["kl_dyn"] + 0.1 * t["kl_rep"] + sum(getattr(cfg.loss, p) * t[p] for p in parts)
    assert torch.allclose(out.loss, total, rtol=1e-5)
    # recompute two terms independently from the returned posterior
    feat = m.rssm.features(out.post)
    prop_ref = (m.decoder.prop(feat) - symlog(batch["prop"])).square().sum(-1).mean()
    assert torch.allclose(t["prop"], prop_ref, rtol=1e-5)
    tgt = head_targets(batch)
    obj = m.heads.nets["obj_state"](feat)
    norm = m.heads.norms["obj_state"]
    obj_ref = (obj - (tgt["obj_state"] - norm.mean.float()) / norm.std).square().sum(-1).mean()
    assert torch.allclose(t["obj_state"], obj_ref, rtol=1e-5)
    pos = norm.denormalize(obj)[..., :3]
    assert torch.allclose(t["obj_pos_err_cm"], 100 * (pos - batch["obj_state"][..., :3]).norm(dim=-1).mean(), rtol=1e-5)
    assert all(torch.isfinite(v) for v in t.values())


def test_gradients_reach_encoder_heads_and_initial_state():
    torch.manual_seed(0)
    cfg = preset("tiny")
    m = WorldModel(cfg)
    batch = batch_for(cfg)
    m.update_normalizers(batch)
    m.loss(batch).loss.backward()
    for name in ["encoder.cnn.layers.0.weight", "encoder.mlp.0.weight", "rssm.init_deter", "rssm.cell.linear.weight",
                 "rssm.post_logits.weight", "rssm.prior_logits.bias", "heads.nets.obj_state.out.weight",
                 "decoder.image.linear.weight"]:
        p = dict(m.named_parameters())[name]
        assert p.grad is not None and float(p.grad.abs().max()) > 0, name


def test_feature_ablations_change_phi():
    cfg = preset("tiny")
    batch = batch_for(cfg)
    base = WorldModel(cfg)
    post, _ = base.observe(batch, sample=False)
    phi = base.features(post)
    assert phi.shape == (8, 4, 32 + 1 + 20 + 1 + 13)
    assert torch.allclose(phi[..., :32], post.deter)
    pr = phi[..., base.feature_slices()["contact"]].detach()
    assert float(pr.min()) >= 0 and float(pr.max()) <= 1  # a probability

    stoch = WorldModel(dataclasses.replace(cfg, feature=FeatureConfig(source="stoch")))
    p2, _ = stoch.observe(batch, sample=False)
    phi2 = stoch.features(p2)
    assert phi2.shape[-1] == 16 + 35 and torch.allclose(phi2[..., :16], p2.stoch.flatten(-2))

    losses_only = WorldModel(dataclasses.replace(cfg, feature=FeatureConfig(heads=False)))
    assert losses_only.feature_dim == 32
    obj_only = WorldModel(dataclasses.replace(cfg, heads=dataclasses.replace(
        cfg.heads, reward=False, privileged=False, contact=False)))
    assert obj_only.feature_dim == 32 + 13 and set(obj_only.heads.names) == {"obj_state"}
    assert "reward" not in obj_only.loss(batch).terms


def test_raw_predictions_are_in_world_units():
    cfg = dataclasses.replace(preset("tiny"), feature=FeatureConfig(predictions="raw"))
    m = WorldModel(cfg)
    batch = batch_for(cfg)
    m.update_normalizers(batch)
    post, _ = m.observe(batch, sample=False)
    phi = m.features(post)
    out = m.heads(m.rssm.features(post))
    sl = m.feature_slices()["obj_state"]
    assert torch.allclose(phi[..., sl], m.heads.norms["obj_state"].denormalize(out["obj_state"]))


@pytest.mark.slow
def test_overfits_a_fixed_batch():
    """Tiny preset, one fixed batch of 4 x 8 synthetic sequences, Adam lr 1e-3: within 150 steps the total loss
    falls >= 10x and the object-position error >= 2x (measured over data seeds 0-3: loss 14.6-15.5x, object
    error 2.7-3.8x from ~35-53 cm; ~2 s on an idle 2-core CPU)."""
    torch.manual_seed(0)
    cfg = preset("tiny")
    cfg.optim.lr = 1e-3
    m = WorldModel(cfg)
    batch = synthetic_sequences(8, 4, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim, seed=0,
                                episode_len=40)
    tr = WMTrainer(m)
    first = tr.train_step(batch)
    for _ in range(149):
        last = tr.train_step(batch)
    assert float(first["loss"]) > 10 * float(last["loss"]), (float(first["loss"]), float(last["loss"]))
    assert float(first["obj_pos_err_cm"]) > 2 * float(last["obj_pos_err_cm"])


def test_head_targets_round_trip_through_their_normalisation():
    cfg = preset("tiny")
    m = WorldModel(cfg)
    batch = batch_for(cfg, T=6, B=3)
    m.update_normalizers(batch)
    tgt = head_targets(batch)
    assert tgt["privileged"].shape == (6, 3, 13 + cfg.heads.ig_dim + 1)
    normed = {n: (m.heads.norms[n].normalize(tgt[n]) if n in m.heads.norms else torch.logit(tgt[n].clamp(1e-4, 1 - 1e-4)))
              for n in m.heads.names}
    normed["contact"] = normed["contact"].unsqueeze(-1)
    back = m.heads.predictions(normed, "raw")
    for n in ("reward", "privileged", "obj_state"):
        assert torch.allclose(back[n], tgt[n], atol=1e-4), n
    assert torch.allclose(back["contact"].squeeze(-1), tgt["contact"], atol=1e-3)
    # world positions metres from the origin normalise to O(1) values
    z = normed["obj_state"][..., :3]
    assert float(z.abs().max()) < 5 and float(tgt["obj_state"][..., 0].mean()) > 1.0


def test_encoder_previous_action_input_and_action_ablation():
    cfg = preset("tiny")
    cfg.encoder.prev_action_input = True
    m = WorldModel(cfg)
    b = batch_for(cfg, T=2, B=2)
    e1 = m.embed(b["prop"], b["image"], b["prev_action"])
    e2 = m.embed(b["prop"], b["image"], b["prev_action"] + 1.0)
    assert e1.shape == (2, 2, m.encoder.out_dim) and not torch.allclose(e1, e2)
    cfg2 = dataclasses.replace(cfg, rssm=dataclasses.replace(cfg.rssm, action_conditioning=False))
    m2 = WorldModel(cfg2)
    assert torch.allclose(m2.embed(b["prop"], b["image"], b["prev_action"]), m2.embed(b["prop"], b["image"], b["prev_action"] + 1))


def test_proprio_only_world_model():
    cfg = preset("tiny")
    cfg.encoder.use_image = False
    m = WorldModel(cfg)
    assert cfg.image_shape is None and m.encoder.cnn is None and m.decoder.image is None
    b = synthetic_sequences(4, 2, cfg.prop_dim, cfg.action_dim, None, ig_dim=cfg.heads.ig_dim)
    assert "image" not in b
    terms = m.loss(b).terms
    assert "image" not in terms and torch.isfinite(terms["loss"])
