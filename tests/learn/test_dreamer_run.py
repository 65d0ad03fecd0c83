# SPDX-License-Identifier: MIT
"""The Dreamer baseline's run (train-dreamer): presets, config resolution and round trip, and one tiny training
iteration through the real HoiEnv on the CPU with the CLI, eval of its checkpoint and the refusals."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.commands._checkpoints import resolve_policy_checkpoint, run_kind
from dreamwarp.config_io import config_from_dict, config_to_dict
from dreamwarp.data.dataset import load_clips
from dreamwarp.errors import UserError
from dreamwarp.learn.runners import dreamer as dr
from dreamwarp.learn.runners.checkpoint import latest_checkpoint
from dreamwarp.learn.runners.dreamer import (
    DreamerRunConfig,
    load_dreamer,
    resolve_config,
)
from dreamwarp.learn.runners.metrics_sink import read_metrics
from dreamwarp.tasks.student_observation import PROPRIO_DIM


def test_presets_tiny_updates_in_its_first_iteration_and_gpu_1k_is_v1s_actor_critic():
    tiny = resolve_config(DreamerRunConfig.from_preset("tiny"))
    r, a = tiny.replay, tiny.algorithm
    env_steps = tiny.num_envs * a.horizon
    assert env_steps * r.train_ratio / (r.batch * r.length) == 1.0  # one gradient step per iteration
    assert a.horizon >= r.length + 1 and r.warmup_env_steps == 0  # ... from the first iteration on
    gpu = resolve_config(DreamerRunConfig.from_preset("gpu-1k"))
    im = gpu.algorithm.imagination
    assert gpu.num_envs == 1024 and (gpu.replay.batch, gpu.replay.length) == (16, 64)  # v1 batch 16 x 64
    assert (im.horizon, im.lam, im.actor_entropy, im.slow_critic_fraction) == (15, 0.95, 3e-4, 0.02)
    assert im.gamma == pytest.approx(0.997, abs=1e-5) and (im.actor_lr, im.critic_lr, im.grad_clip) == (3e-5, 3e-5, 100.0)
    assert gpu.algorithm.nets.bins == 255 and gpu.wm_config.rssm.deter == 128  # the DreamMimic (student's) RSSM


def test_resolution_round_trip_and_one_setting_one_place():
    cfg = resolve_config(DreamerRunConfig.from_preset("tiny"))
    wm = cfg.wm_config
    assert wm.prop_dim == PROPRIO_DIM + 154 and wm.action_dim == 153 and wm.image_shape == (2, 32, 32)
    h = wm.heads
    assert h.reward and not (h.privileged or h.contact or h.obj_state)  # no privileged targets
    assert wm.replay == cfg.replay
    changed = dataclasses.replace(cfg, replay=dataclasses.replace(cfg.replay, train_ratio=3.0))
    assert changed.wm_config.replay.train_ratio == 3.0  # the run's replay is the world model's
    d = json.loads(json.dumps(config_to_dict(cfg)))
    assert run_kind(d) == "dreamer"
    assert config_from_dict(DreamerRunConfig, d) == cfg
    bad = dataclasses.replace(wm, prop_dim=12)
    with pytest.raises(UserError, match="prop_dim 12"):
        resolve_config(dataclasses.replace(cfg, wm_config=bad))
    env = cfg.env_config()
    assert env.camera and env.groups == ("proprio", "goal")  # no teacher or privileged group is built


def _short_clips(folder: Path, frames: int = 10) -> Path:
    folder.mkdir()
    for clip in [c for c in load_clips(None).clips if c.object_name == "box"][:2]:
        cut = {f.name: getattr(clip, f.name)[:frames] for f in dataclasses.fields(clip)
               if isinstance(getattr(clip, f.name), torch.Tensor)}
        dataclasses.replace(clip, **cut).save(folder / f"{clip.name}.pt")
    return folder


@pytest.mark.slow
def test_one_tiny_iteration_through_the_real_env_then_eval(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train-dreamer", "--out", str(out), "--object", "box", "--iterations", "1", "--seed", "3",
                 "--train-ratio", "1.0"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert run_kind(saved) == "dreamer" and saved["seed"] == 3 and saved["object_name"] == "box"
    rows = read_metrics(out)
    assert len(rows) == 1
    m = rows[0]
    assert m["loss/wm/updates"] == 1 and m["loss/ac/updates"] == 1  # every phase ran in the first iteration
    for k in ("loss/wm/image", "loss/wm/prop", "loss/wm/reward", "loss/wm/cont", "loss/ac/actor", "loss/ac/critic"):
        assert k in m and m[k] == m[k], k  # present and not NaN
    ckpt = latest_checkpoint(out)
    _, model, cfg = load_dreamer(ckpt)
    assert cfg.wm_config == resolve_config(cfg).wm_config and model.heads.names == ("reward",)
    assert resolve_policy_checkpoint(out, kinds=("dreamer",)) == ckpt
    # eval takes the checkpoint: camera on, proprio + goal + image, the actor's mode
    data = _short_clips(tmp_path / "clips")
    assert main(["eval", str(out), "--data", str(data), "--out", str(tmp_path / "ev")]) == 0
    assert "| box | 2 |" in capsys.readouterr().out
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["summary"]["all"]["clips"] == 2 and all(0 < c["steps"] <= 10 for c in summary["clips"])
    # refusals, one line each: a resume that changes a setting, a teacher-only command
    assert main(["train-dreamer", "--out", str(out), "--resume", "--num-envs", "3"]) == 2
    assert "--num-envs" in capsys.readouterr().err
    assert main(["train-dreamer", "--out", str(out)]) == 2  # the folder holds a run
    assert main(["record-rollouts", str(out), "--out", str(tmp_path / "r"), "--steps", "2", "--num-envs", "1"]) == 2
    assert "is a dreamer run" in capsys.readouterr().err
    env = dr.make_env(cfg, num_envs=2)
    assert set(env.reset()) == {"proprio", "goal", "image"}
