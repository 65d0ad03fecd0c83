# SPDX-License-Identifier: MIT
"""``dreamwarp train-wm`` / ``eval-wm`` end to end on synthetic rollouts: files, exact resume, clear refusals."""

from __future__ import annotations

import json

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.learn.rollouts.synthetic import write_synthetic_rollouts
from dreamwarp.learn.world_model.run import load_world_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.slow
def test_train_resume_is_exact_and_eval_runs(tmp_path, capsys):
    roll = write_synthetic_rollouts(tmp_path / "roll", steps=30, num_envs=6, prop_dim=12, action_dim=4,
                                    image_shape=(2, 16, 16), ig_dim=6, chunk_steps=16, episode_len=10)
    common = ["--rollouts", str(roll), "--log-every", "3", "--holdout-envs", "2"]
    assert main(["train-wm", *common, "--preset", "tiny", "--out", str(tmp_path / "full"), "--steps", "8"]) == 0
    assert main(["train-wm", *common, "--preset", "tiny", "--out", str(tmp_path / "part"), "--steps", "5"]) == 0
    assert main(["train-wm", *common, "--out", str(tmp_path / "part"), "--steps", "8", "--resume"]) == 0
    full, ck_full = load_world_model(tmp_path / "full")
    part, ck_part = load_world_model(tmp_path / "part" / "checkpoint.pt")
    assert ck_full["step"] == ck_part["step"] == 8
    for (k, a), b in zip(full.state_dict().items(), part.state_dict().values()):
        assert torch.equal(a, b), k
    cfg = json.loads((tmp_path / "full" / "config.json").read_text())
    assert cfg["preset"] == "tiny" and cfg["prop_dim"] == 12 and cfg["encoder"]["image_size"] == 16
    metrics = [json.loads(line) for line in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in metrics] == [3, 6, 8] and all("kl_dyn" in m for m in metrics)
    ev = json.loads((tmp_path / "full" / "eval.json").read_text())
    assert ev["envs"] == [4, 6] and ev["steps"] > 0
    capsys.readouterr()
    assert main(["eval-wm", "--checkpoint", str(tmp_path / "full"), "--rollouts", str(roll), "--envs", "4:",
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["checkpoint_step"] == 8
    assert res["obj_pos_err_cm_mean"] == ev["obj_pos_err_cm_mean"]  # same envs, same model: same number


def test_refusals(tmp_path, capsys):
    roll = write_synthetic_rollouts(tmp_path / "roll", steps=10, num_envs=2, prop_dim=12, action_dim=4,
                                    image_shape=(2, 16, 16), ig_dim=6)
    out = str(tmp_path / "run")
    assert main(["train-wm", "--rollouts", str(roll), "--out", out, "--resume", "--preset", "tiny"]) == 2  # nothing yet
    assert main(["train-wm", "--rollouts", str(roll), "--out", out, "--preset", "tiny", "--steps", "1"]) == 0
    assert main(["train-wm", "--rollouts", str(roll), "--out", out, "--preset", "tiny", "--steps", "2"]) == 2  # exists
    assert main(["train-wm", "--rollouts", str(roll), "--out", out, "--preset", "default", "--resume"]) == 2
    assert main(["train-wm", "--rollouts", str(roll), "--out", out, "--resume", "--seed", "1", "--steps", "2"]) == 2
    other = write_synthetic_rollouts(tmp_path / "other", steps=10, num_envs=2, prop_dim=13, action_dim=4,
                                     image_shape=(2, 16, 16), ig_dim=6)
    capsys.readouterr()
    assert main(["train-wm", "--rollouts", str(other), "--out", out, "--resume", "--steps", "2"]) == 2
    assert "do not match" in capsys.readouterr().err
