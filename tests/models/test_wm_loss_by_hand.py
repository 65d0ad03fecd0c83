# SPDX-License-Identifier: MIT
"""World-model loss terms against values computed by hand in float64 numpy on a tiny batch (G.1, G.2).

Every network after the RSSM is replaced by a constant output, so each term depends only on the
batch and the chosen constants: image MSE summed over pixels (uint8 / 255 targets), proprio MSE in
symlog space, the regression heads' squared error in units normalised by the batch's own statistics
(population variance, std floor), the contact head's binary cross-entropy, their weighted sum, and the
object-position error in cm. The KL part has its own hand test (tests/models/test_distributions.py);
here its scales are 0, so the total is the weighted sum alone.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
from dreamwarp.models.wm_config import preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")

T, B = 3, 2
SCALES = {"image": 1.0, "prop": 2.0, "reward": 0.5, "privileged": 0.25, "contact": 3.0, "obj_state": 1.5}


class Const(torch.nn.Module):
    """Outputs ``value`` [*shape] for every input row [..., F]."""

    def __init__(self, value: np.ndarray) -> None:
        super().__init__()
        self.value = torch.tensor(value, dtype=torch.float32)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.value.expand(feat.shape[:-1] + self.value.shape)


def _symlog(x: np.ndarray) -> np.ndarray:
    return np.sign(x) * np.log1p(np.abs(x))


def _normalised(x: np.ndarray, min_std: float) -> np.ndarray:
    """(x - mean) / max(std, floor) over all [T, B] samples of the last dim (population variance)."""
    flat = x.reshape(-1, x.shape[-1])
    return (x - flat.mean(0)) / np.maximum(flat.std(0), min_std)


def test_every_loss_term_and_the_total_by_hand():
    torch.manual_seed(0)
    cfg = preset("tiny")
    cfg.loss.dyn_scale = cfg.loss.rep_scale = 0.0
    for k, v in SCALES.items():
        setattr(cfg.loss, k, v)
    model = WorldModel(cfg)
    batch = synthetic_sequences(T, B, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim, episode_len=2)
    batch["image"] = (batch["image"] * 255).round().to(torch.uint8)  # as recorded rollouts store them
    g = np.random.default_rng(0)
    c_img = g.uniform(0, 1, cfg.image_shape)
    c_prop = g.normal(size=cfg.prop_dim)
    c_heads = {"reward": g.normal(size=1), "privileged": g.normal(size=cfg.heads.privileged_dim), "contact": np.array([0.7]),
               "obj_state": g.normal(size=13)}
    model.decoder.image = Const(c_img)
    model.decoder.prop = Const(c_prop)
    for name, value in c_heads.items():
        model.heads.nets[name] = Const(value)
    model.update_normalizers(batch)
    out = model.loss(batch)

    b = {k: v.double().numpy() for k, v in batch.items() if k != "image"}
    img = batch["image"].numpy().astype(np.float64) / 255.0  # uint8 images
    contact = b["obj_contact"]
    min_std = cfg.heads.norm_min_std
    priv = np.concatenate([b["obj_state"], b["ig"], contact[..., None]], -1)
    sig = 1 / (1 + np.exp(-0.7))
    hand = {
        "image": ((c_img - img) ** 2).reshape(T, B, -1).sum(-1).mean(),
        "prop": ((c_prop - _symlog(b["prop"])) ** 2).sum(-1).mean(),
        "reward": ((c_heads["reward"] - _normalised(b["reward"][..., None], min_std)) ** 2).sum(-1).mean(),
        "privileged": ((c_heads["privileged"] - _normalised(priv, min_std)) ** 2).sum(-1).mean(),
        "contact": -(contact * np.log(sig) + (1 - contact) * np.log(1 - sig)).mean(),
        "obj_state": ((c_heads["obj_state"] - _normalised(b["obj_state"], min_std)) ** 2).sum(-1).mean(),
    }
    assert 0 < contact.mean() < 1 and img.std() > 0  # both contact labels and varied pixels in the batch
    for k, v in hand.items():
        assert float(out.terms[k]) == pytest.approx(v, rel=1e-4), k
    assert float(out.loss.detach()) == pytest.approx(sum(SCALES[k] * v for k, v in hand.items()), rel=1e-4)
    # the object-position error: the head's constant, de-normalised with the batch statistics, against the truth
    pos = b["obj_state"][..., :3]
    flat = pos.reshape(-1, 3)
    pred = c_heads["obj_state"][:3] * np.maximum(flat.std(0), min_std) + flat.mean(0)
    assert float(out.terms["obj_pos_err_cm"]) == pytest.approx(100 * np.linalg.norm(pred - pos, axis=-1).mean(), rel=1e-4)
