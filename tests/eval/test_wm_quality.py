# SPDX-License-Identifier: MIT
"""World-model head quality: cm errors against hand-made predictions, burn-in, and a run on synthetic data."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.eval.wm_quality import evaluate_predictions, evaluate_world_model, position_error_cm, steps_since_first
from dreamwarp.learn.synthetic_rollouts import synthetic_sequences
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


def test_evaluate_world_model_on_synthetic_sequences():
    torch.manual_seed(0)
    cfg = preset("tiny")
    model = WorldModel(cfg)
    data = synthetic_sequences(12, 5, cfg.prop_dim, cfg.action_dim, cfg.image_shape, ig_dim=cfg.heads.ig_dim, episode_len=6)
    model.update_normalizers(data)
    q = evaluate_world_model(model, data, burn_in=1, env_batch=2)
    assert q.steps == int((steps_since_first(data["is_first"]) >= 1).sum())
    for v in q.to_dict().values():
        assert v is not None and v == v  # finite numbers, no NaN
    assert q.baseline_obj_pos_err_cm > 0
