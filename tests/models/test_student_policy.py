# SPDX-License-Identifier: MIT
"""The student policy (docs/student.md#policy): sizes, the written-out encoder layer against PyTorch's,
one result in every grad/eval mode, dropout only on request, which inputs reach the network (ablations, the paper's
1189 truncation, the object-pose goal), the normaliser's scope, and the fit to a world model's features."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.models.student_policy import (
    FusionLayer,
    StudentPolicy,
    StudentPolicyConfig,
)
from dreamwarp.models.wm_config import FeatureConfig, HeadsConfig, preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = {"proprio_dim": 10, "goal_horizons": 2, "goal_per_horizon": 9, "goal_object_start": 2, "goal_object_dim": 7,
         "latent_dim": 6, "pred_dim": 5, "prop_hidden": (16,), "token_dim": 8, "heads": 2, "ff_dim": 12,
         "actor_hidden": (8,), "critic_hidden": (8,), "action_dim": 3}


def _small(**kw) -> StudentPolicy:
    torch.manual_seed(0)
    return StudentPolicy(StudentPolicyConfig(**{**SMALL, **kw}))


def test_default_sizes_are_dreammimic():
    c = StudentPolicyConfig()
    assert (c.goal_dim, c.prop_input_dim, c.obs_dim) == (154, 1195, 1041 + 154 + 128 + 185)
    assert c.replace(paper_prop_truncation=True).prop_input_dim == 1189
    assert c.replace(goal_mode="object_pose").prop_input_dim == 1041 + 14
    p = StudentPolicy(c)
    widths = [m.out_features for m in p.prop_token if isinstance(m, torch.nn.Linear)]
    assert widths == [512, 256, 256, 256] and p.prop_token[0].in_features == 1195
    assert (p.latent_token.in_features, p.pred_token.in_features, len(p.layers)) == (128, 185, 2)
    assert [m.out_features for m in p.actor if isinstance(m, torch.nn.Linear)] == [512, 256, 256, 153]
    assert [m.out_features for m in p.critic if isinstance(m, torch.nn.Linear)] == [512, 256, 256, 1]
    assert torch.allclose(p.std, torch.full((153,), torch.exp(torch.tensor(-2.9)).item()))
    obs = torch.randn(5, c.obs_dim)
    out = p.act(obs)
    assert out.actions.shape == (5, 153) and out.value.shape == (5,) and out.log_prob.shape == (5,)


def test_fusion_layer_is_pytorchs_post_norm_encoder_layer():
    torch.manual_seed(1)
    ref = torch.nn.TransformerEncoderLayer(16, 4, 24, 0.1, activation="gelu", batch_first=True, norm_first=False)
    mine = FusionLayer(16, 4, 24, 0.1)
    mine.load_from_torch(ref)
    ref.train()  # the regular path; dropout 0 below via a copy
    ref.dropout.p = ref.dropout1.p = ref.dropout2.p = ref.self_attn.dropout = 0.0
    x = torch.randn(7, 3, 16)
    assert torch.allclose(mine(x), ref(x), atol=1e-5)


def test_one_result_under_no_grad_and_autograd_and_in_eval_or_train_mode():
    p = StudentPolicy(StudentPolicyConfig())
    obs = torch.randn(64, p.obs_dim)
    p.eval()
    with torch.no_grad():
        mu0, v0 = p.forward_parts(obs)  # the rollout
    p.train()
    mu1, v1 = p.forward_parts(obs)  # the update
    assert torch.equal(mu0, mu1) and torch.equal(v0, v1)
    assert torch.equal(p.evaluate(obs, mu0)[0], p.log_prob(mu0, mu0))
    # dropout only when asked for and in train mode
    assert not torch.equal(p.mu(obs, dropout=True), mu1)
    p.eval()
    assert torch.equal(p.mu(obs, dropout=True), mu1)


def test_token3_ablation_and_latent_width():
    p = _small(pred_dim=0)
    assert p.pred_token is None and p.obs_dim == 10 + 18 + 6
    obs = torch.randn(4, p.obs_dim, requires_grad=True)
    p.mu(obs).sum().backward()
    assert obs.grad[:, 28:].abs().sum() > 0  # the latent reaches the network
    s = _small(latent_dim=16, latent_source="stoch")
    assert s.latent_token.in_features == 16


def _input_gradient(p: StudentPolicy, n: int = 6) -> torch.Tensor:
    obs = torch.randn(n, p.obs_dim, requires_grad=True)
    p.normalizer.update(torch.randn(50, p.cfg.prop_input_dim))
    p.mu(obs).sum().backward()
    return obs.grad.abs().sum(0)  # [obs_dim]: which columns reach mu


def test_which_goal_columns_reach_the_policy():
    full = _input_gradient(_small())
    assert (full > 0).all()
    g = _input_gradient(_small(goal_mode="object_pose"))
    goal = g[10:28].reshape(2, 9)  # per horizon: 2 other values, then object pos 3 + quat 4
    assert (goal[:, :2] == 0).all() and (goal[:, 2:] > 0).all()
    assert (g[:10] > 0).all() and (g[28:] > 0).all()
    t = _input_gradient(_small(paper_prop_truncation=True, paper_prop_dim=22))
    assert (t[:22] > 0).all() and (t[22:28] == 0).all() and (t[28:] > 0).all()  # the last 6 goal values dropped


def test_normalizer_sees_only_proprio_and_goal():
    p = _small(goal_mode="object_pose")
    obs = torch.randn(30, p.obs_dim) * 3 + 1
    p.update_normalizers(obs)
    assert p.normalizer.dim == 10 + 14
    assert torch.allclose(p.normalizer.mean.float(), torch.cat([obs[:, :10], obs[:, 12:19], obs[:, 21:28]], -1).mean(0),
                          atol=1e-4)
    with pytest.raises(ValueError, match="expected 39"):
        p.mu(torch.randn(2, 38))
    with pytest.raises(ValueError, match="goal"):
        p.pack(torch.randn(2, 10), torch.randn(2, 17), torch.randn(2, 11))


@pytest.mark.parametrize("feature, heads", [
    (FeatureConfig(), HeadsConfig(units=32, reward_layers=1, privileged_layers=1, contact_layers=1, obj_state_layers=1, ig_dim=6)),
    (FeatureConfig(source="stoch"), HeadsConfig(units=32, ig_dim=6)),
    (FeatureConfig(heads=False), HeadsConfig(units=32, ig_dim=6)),
    (FeatureConfig(), HeadsConfig(units=32, ig_dim=6, reward=False, privileged=False, contact=False)),  # RecH + obj state
])
def test_config_fits_the_world_models_features(feature, heads):
    cfg = preset("tiny")
    cfg.feature, cfg.heads = feature, heads
    wm = WorldModel(cfg)
    c = StudentPolicyConfig.for_world_model(cfg, proprio_dim=8, goal_horizons=2, goal_per_horizon=2, goal_object_start=0,
                                            goal_object_dim=2)
    assert (c.latent_dim, c.latent_dim + c.pred_dim) == (wm.latent_feature_dim, wm.feature_dim)
    assert c.latent_source == feature.source and c.action_dim == cfg.action_dim
    assert StudentPolicyConfig.for_world_model(preset("default")).pred_dim == 185


def test_bad_config_is_an_error():
    with pytest.raises(ValueError, match="goal_mode"):
        StudentPolicyConfig(goal_mode="x")
    with pytest.raises(ValueError, match="exclude"):
        StudentPolicyConfig(goal_mode="object_pose", paper_prop_truncation=True)
    with pytest.raises(ValueError, match="multiple"):
        StudentPolicyConfig(token_dim=250)


def test_log_prob_and_entropy_are_the_gaussians():
    p = _small()
    g = torch.Generator().manual_seed(2)
    mu, a = torch.randn(5, 3, generator=g), torch.randn(5, 3, generator=g) * 0.1
    normal = torch.distributions.Normal(mu, p.std.expand_as(mu))
    assert torch.allclose(p.log_prob(mu, a), normal.log_prob(a).sum(-1), rtol=1e-5)
    assert torch.allclose(p.entropy(mu), normal.entropy().sum(-1))
