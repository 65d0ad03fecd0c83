# SPDX-License-Identifier: MIT
"""Prediction quality of the world model's heads on held-out sequences (BENCHMARKS.md).

The main number is the object-position error, in cm, of the object-state head when the model filters
images + proprio (posterior, mode) along whole recorded sequences: ||x_obj_hat[:3] - obj_pos|| x 100. Steps within
``burn_in`` steps after an episode start are left out (the latent has seen too little). For context the same
error is given for a constant prediction, the normaliser's mean position (what a model that learnt nothing would
score), and the contact-head accuracy and reward-head MAE where those heads exist.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from dreamwarp.models.heads import head_targets
from dreamwarp.models.world_model import WorldModel


@dataclass
class WMQuality:
    steps: int  # evaluated (env, step) pairs
    obj_pos_err_cm_mean: float
    obj_pos_err_cm_median: float
    obj_pos_err_cm_p90: float
    baseline_obj_pos_err_cm: float  # constant prediction: the normaliser's mean object position
    contact_accuracy: float | None
    reward_mae: float | None

    def to_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


def steps_since_first(is_first: torch.Tensor) -> torch.Tensor:
    """[T, N] bool -> [T, N] long: steps since the latest is_first (step 0 counts as a start)."""
    T, N = is_first.shape
    out = torch.zeros(T, N, dtype=torch.long, device=is_first.device)
    run = torch.zeros(N, dtype=torch.long, device=is_first.device)
    for t in range(T):
        run = torch.where(is_first[t] | (t == 0), torch.zeros_like(run), run + 1)
        out[t] = run
    return out


def position_error_cm(pred_obj_state: torch.Tensor, true_obj_state: torch.Tensor) -> torch.Tensor:
    """Euclidean error of the first three components (metres) in cm: [..., 13] x 2 -> [...]."""
    return 100.0 * (pred_obj_state[..., :3] - true_obj_state[..., :3]).norm(dim=-1)


@torch.no_grad()
def predict_sequences(model: WorldModel, data: dict[str, torch.Tensor], env_batch: int = 64) -> dict[str, torch.Tensor]:
    """Filter whole sequences [T, N] (posterior mode) in groups of ``env_batch`` envs -> head predictions in
    target units [T, N, dim] (contact as a probability)."""
    device = next(model.parameters()).device
    N = data["is_first"].shape[1]
    outs: list[dict[str, torch.Tensor]] = []
    for lo in range(0, N, env_batch):
        part = {k: v[:, lo:lo + env_batch].to(device) for k, v in data.items()}
        post, _ = model.observe(part, sample=False)
        outs.append(model.heads.predictions(model.heads(model.rssm.features(post)), "raw"))
    return {k: torch.cat([o[k] for o in outs], dim=1) for k in outs[0]}


def evaluate_predictions(preds: dict[str, torch.Tensor], data: dict[str, torch.Tensor], baseline_pos: torch.Tensor,
                         burn_in: int = 5) -> WMQuality:
    """Scores of head predictions [T, N, ...] against the recorded targets (see the module docstring)."""
    if "obj_state" not in preds:
        raise ValueError("evaluate_predictions: the model has no object-state head (heads.obj_state is off)")
    device = preds["obj_state"].device
    data = {k: v.to(device) for k, v in data.items()}
    keep = steps_since_first(data["is_first"]) >= burn_in
    n = int(keep.sum())
    if n == 0:
        raise ValueError(f"evaluate_predictions: no step is {burn_in} or more steps after an episode start")
    targets = head_targets(data)
    err = position_error_cm(preds["obj_state"], targets["obj_state"])[keep]
    base = (100.0 * (baseline_pos.to(device).float() - targets["obj_state"][..., :3]).norm(dim=-1))[keep]
    contact_acc = None
    if "contact" in preds:
        contact_acc = float(((preds["contact"].squeeze(-1) > 0.5).float() == targets["contact"])[keep].float().mean())
    reward_mae = None
    if "reward" in preds:
        reward_mae = float((preds["reward"].squeeze(-1) - targets["reward"].squeeze(-1)).abs()[keep].mean())
    return WMQuality(steps=n, obj_pos_err_cm_mean=float(err.mean()), obj_pos_err_cm_median=float(err.median()),
                     obj_pos_err_cm_p90=float(torch.quantile(err, 0.9)), baseline_obj_pos_err_cm=float(base.mean()),
                     contact_accuracy=contact_acc, reward_mae=reward_mae)


def evaluate_world_model(model: WorldModel, data: dict[str, torch.Tensor], burn_in: int = 5,
                         env_batch: int = 64) -> WMQuality:
    """Object-position error (cm) and companions of ``model`` on recorded sequences [T, N] (wm_batch fields)."""
    if "obj_state" not in model.heads.norms:
        raise ValueError("evaluate_world_model: the model has no object-state head (heads.obj_state is off)")
    preds = predict_sequences(model, data, env_batch)
    baseline = model.heads.norms["obj_state"].mean[:3]
    return evaluate_predictions(preds, data, baseline, burn_in)
