# SPDX-License-Identifier: MIT
"""The direct students' image encoders and policy (docs/student.md#direct-visual-students): output shapes, the gradient reaching the
encoder through the policy's action and value, the image actually read, batch independence (no BatchNorm: the PPO
ratio), the flat observation's layout, and the checks of bad sizes."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from dreamwarp.models.direct_student import DirectStudentPolicy, direct_policy_config
from dreamwarp.models.image_encoders import (
    ENCODERS,
    ImageEncoderConfig,
    build_encoder,
    import_torchvision,
)
from dreamwarp.models.student_policy import StudentPolicyConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# tiny sizes: a small ViT, the strided ResNet stem (the same network, 16x less compute)
SMALL = ImageEncoderConfig(resnet_stem="imagenet", vit_dim=32, vit_layers=1, vit_heads=2, vit_mlp=64)
POLICY = StudentPolicyConfig(action_dim=5, proprio_dim=6, goal_horizons=2, goal_per_horizon=3, goal_object_start=0,
                             goal_object_dim=3, prop_hidden=(16,), token_dim=16, layers=1, heads=2, ff_dim=32,
                             actor_hidden=(16,), critic_hidden=(16,))


def _images(n: int, seed: int = 0) -> torch.Tensor:
    return torch.rand(n, 2, 32, 32, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("kind,dim", [("resnet18", 512), ("cnn", 256), ("vit", 32)])
def test_encoder_output_shape_and_batch_independence(kind, dim):
    enc = build_encoder(kind, SMALL).train()
    x = _images(3)
    y = enc(x)
    assert y.shape == (3, dim) == (3, SMALL.out_dim(kind)) and torch.isfinite(y).all()
    # per-sample: the first image's embedding does not depend on the rest of the batch (train mode, as in PPO's update)
    torch.testing.assert_close(enc(x[:1]), y[:1], rtol=1e-5, atol=1e-5)
    assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in enc.modules())
    assert not torch.allclose(enc(_images(3, seed=1)), y)  # it reads the image


def test_resnet18_is_torchvisions_with_the_32x32_stem():
    tv = import_torchvision()
    enc = build_encoder("resnet18", ImageEncoderConfig())
    ref = tv.models.resnet18(weights=None)
    conv1 = enc.net.conv1
    assert (conv1.in_channels, conv1.kernel_size, conv1.stride) == (2, (3, 3), (1, 1))
    assert isinstance(enc.net.maxpool, nn.Identity) and isinstance(enc.net.fc, nn.Identity)
    # every other layer has torchvision ResNet-18's shape (conv1 and fc excepted), norms GroupNorm of the same widths
    mine = {k: v.shape for k, v in enc.net.state_dict().items() if not k.startswith(("conv1", "fc"))}
    theirs = {k: v.shape for k, v in ref.state_dict().items()
              if not k.startswith(("conv1", "fc")) and not k.endswith(("running_mean", "running_var", "num_batches_tracked"))}
    assert mine == theirs
    assert enc(_images(2)).shape == (2, 512)
    stem = build_encoder("resnet18", SMALL).net.conv1
    assert (stem.kernel_size, stem.stride) == ((7, 7), (2, 2))


@pytest.mark.parametrize("kind", ENCODERS)
def test_direct_policy_gradient_reaches_the_encoder(kind):
    torch.manual_seed(0)
    cfg = direct_policy_config(POLICY, kind, SMALL)
    pol = DirectStudentPolicy(cfg, kind, SMALL)
    n = 4
    g = torch.Generator().manual_seed(1)
    proprio, goal, image = torch.randn(n, 6, generator=g), torch.randn(n, 6, generator=g), _images(n)
    obs = pol.pack(proprio, goal, image)
    assert obs.shape == (n, 6 + 6 + 2 * 32 * 32) == (n, pol.obs_dim)
    prop, img, preds = pol.split(obs)
    torch.testing.assert_close(img, image, rtol=0, atol=0)  # the layout round-trips
    assert preds is None and prop.shape == (n, 12)
    torch.testing.assert_close(pol.pack(proprio, goal, image.flatten(1)), obs, rtol=0, atol=0)
    mu, value = pol.forward_parts(obs)
    assert mu.shape == (n, 5) and value.shape == (n,)
    for out in (mu.square().sum(), value.sum()):  # both heads train the encoder
        pol.zero_grad()
        out.backward(retain_graph=True)
        grads = [p.grad for p in pol.encoder.parameters()]
        assert all(gr is not None for gr in grads) and sum(float(gr.abs().sum()) for gr in grads) > 0
    # the action depends on the image, and the PPO interface is deterministic (dropout only when asked)
    with torch.no_grad():
        other = pol.pack(proprio, goal, _images(n, seed=5))
        assert not torch.allclose(pol.mu(other), pol.mu(obs))
        torch.testing.assert_close(pol.act(obs, deterministic=True).mu, pol.mu(obs), rtol=0, atol=0)


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="unknown image encoder"):
        build_encoder("alexnet")
    with pytest.raises(ValueError, match="vit_patch"):
        ImageEncoderConfig(vit_patch=5)
    with pytest.raises(ValueError, match="resnet_stem"):
        ImageEncoderConfig(resnet_stem="tiny")
    with pytest.raises(ValueError, match="direct_policy_config"):
        DirectStudentPolicy(POLICY, "cnn", SMALL)  # latent_dim of the world model's, not the encoder's
    pol = DirectStudentPolicy(direct_policy_config(POLICY, "cnn", SMALL), "cnn", SMALL)
    with pytest.raises(ValueError, match="image has shape"):
        pol.pack(torch.zeros(1, 6), torch.zeros(1, 6), torch.zeros(1, 2, 16, 16))
    with pytest.raises(ValueError, match="features"):
        pol.split(torch.zeros(1, 7))
