# SPDX-License-Identifier: MIT
"""World-model head quality: cm errors against hand-made predictions, burn-in, and a run on synthetic data."""

from __future__ import annotations

import math

import pytest
import torch

from dreamwarp.learn.world_model.quality import (
    evaluate_predictions,
    evaluate_world_model,
    position_error_cm,
    predict_sequences,
    steps_since_first,
)
from dreamwarp.learn.rollouts.synthetic import synthetic_sequences
from dreamwarp.learn.world_model.trainer import WorldModelFilter
from dreamwarp.models.wm_config import preset
from dreamwarp.models.world_model import WorldModel

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_position_error_and_steps_since_first():
    a = torch.zeros(2, 13)
    b = torch.zeros(2, 13)
    b[0, :3] = torch.tensor([0.03, 0.04, 0.0])  # 5 cm
    b[1, 3:] = 7.0  # quaternion / velocity differences do not count
    assert torch.allclose(position_error_cm(a, b), torch.tensor([5.0, 0.0]))
    first = torch.tensor([[True, True], [False, False], [True, False], [False, False]])
    assert steps_since_first(first).tolist() == [[0, 0], [1, 1], [0, 2], [1, 3]]


def test_evaluate_predictions_with_a_known_offset_and_burn_in():
    T, N = 6, 3
    data = synthetic_sequences(T, N, 4, 2, None, ig_dim=3, episode_len=100)
    preds = {"obj_state": data["obj_state"].clone(), "contact": data["obj_contact"].unsqueeze(-1).clone(),
             "reward": data["reward"].unsqueeze(-1) + 0.25}
    preds["obj_state"][..., 2] += 0.10  # 10 cm too high everywhere...
    preds["obj_state"][0, :, 0] += 5.0  # ...and 5 m off at step 0, which the burn-in must hide
    preds["contact"][3:] = 1 - preds["contact"][3:]  # wrong on half of the kept steps (steps 3-5 of 2..5)
    q = evaluate_predictions(preds, data, baseline_pos=data["obj_state"][..., :3].reshape(-1, 3).mean(0), burn_in=2)
    assert q.steps == (T - 2) * N
    assert q.obj_pos_err_cm_mean == pytest.approx(10.0, rel=1e-4)
    assert q.obj_pos_err_cm_p90 == pytest.approx(10.0, rel=1e-4)
    assert q.reward_mae == pytest.approx(0.25, rel=1e-5)
    assert q.contact_accuracy == pytest.approx(1 / 4)
    with pytest.raises(ValueError, match="no step"):
        evaluate_predictions(preds, data, torch.zeros(3), burn_in=T)


class _ConstHead(torch.nn.Module):
    """A head whose output is ``value`` [dim] for every feature (normalised units)."""

    def __init__(self, value: torch.Tensor) -> None:
        super().__init__()
        self.value = value

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.value.expand(feat.shape[:-1] + self.value.shape)


def _model_and_data(episode_len: int = 6):
    torch.manual_seed(0)
    cfg = preset("tiny")
    model = WorldModel(cfg)
    data = synthetic_sequences(12, 5, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim,
                               episode_len=episode_len)
    model.update_normalizers(data)
    return model, data


def test_evaluate_world_model_on_synthetic_sequences():
    model, data = _model_and_data()
    q = evaluate_world_model(model, data, burn_in=1, env_batch=2)
    keep = steps_since_first(data["is_first"]) >= 1
    assert q.steps == int(keep.sum()) < 12 * 5
    for k, v in q.to_dict().items():
        assert v is not None and math.isfinite(v), k
    # the batched path (groups of 2 envs, the last one short) equals filtering all 5 envs at once
    whole = evaluate_world_model(model, data, burn_in=1, env_batch=5)
    assert q.to_dict() == pytest.approx(whole.to_dict(), rel=1e-5)
    p2, p5 = predict_sequences(model, data, env_batch=2), predict_sequences(model, data, env_batch=5)
    for k in p5:
        torch.testing.assert_close(p2[k], p5[k], rtol=1e-5, atol=1e-5)
    # ... and both equal the step-by-step filter (posterior mode), the path a policy uses online
    filt = WorldModelFilter(model, 5, sample=False)
    for t in range(12):
        filt.step(data["prop"][t], data["image"][t], data["prev_action"][t], data["is_first"][t])
        torch.testing.assert_close(filt.predictions["obj_state"], p5["obj_state"][t], rtol=1e-4, atol=1e-4)
    # the scores by hand from those predictions and the recorded object positions
    err = 100 * (p5["obj_state"][..., :3] - data["obj_state"][..., :3]).norm(dim=-1)[keep]
    assert q.obj_pos_err_cm_mean == pytest.approx(float(err.mean()), rel=1e-5)
    mean_pos = data["obj_state"][..., :3].reshape(-1, 3).double().mean(0)  # the normaliser saw exactly this data
    base = 100 * (mean_pos.float() - data["obj_state"][..., :3]).norm(dim=-1)[keep]
    assert q.baseline_obj_pos_err_cm == pytest.approx(float(base.mean()), rel=1e-5)


def test_a_model_predicting_the_mean_scores_the_baseline():
    """An object-state head stuck at 0 (normalised) predicts the normaliser's mean: exactly the baseline's error;
    one at +1 in normalised z predicts the mean plus one std in z, scored here by hand."""
    model, data = _model_and_data()
    model.heads.nets["obj_state"] = _ConstHead(torch.zeros(13))
    q = evaluate_world_model(model, data, burn_in=2)
    assert q.obj_pos_err_cm_mean == pytest.approx(q.baseline_obj_pos_err_cm, rel=1e-6)
    assert q.obj_pos_err_cm_mean > 0
    norm = model.heads.norms["obj_state"]
    shift = torch.zeros(13)
    shift[2] = 1.0
    model.heads.nets["obj_state"] = _ConstHead(shift)
    q2 = evaluate_world_model(model, data, burn_in=2)
    want = norm.mean[:3].float() + torch.tensor([0.0, 0.0, 1.0]) * norm.std[:3]
    keep = steps_since_first(data["is_first"]) >= 2
    err = 100 * (want - data["obj_state"][..., :3]).norm(dim=-1)[keep]
    assert q2.obj_pos_err_cm_mean == pytest.approx(float(err.mean()), rel=1e-5)
