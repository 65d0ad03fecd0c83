# SPDX-License-Identifier: MIT
"""scripts/run_onnx_policy.py, the robot-side example of docs/deployment.md, runs with onnxruntime and numpy alone
(torch, warp and dreamwarp made unimportable in its process) and its control loop gives the eval adapter's actions,
recurrent state and the PD targets of the contract's action mapping."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from students import DEPLOY_EXTRA

pytest.importorskip("onnx", reason=DEPLOY_EXTRA)
pytest.importorskip("onnxruntime", reason=DEPLOY_EXTRA)

from dreamwarp.deploy.onnx_export import export_onnx  # noqa: E402
from dreamwarp.env.actions import pd_action_offset_scale  # noqa: E402
from dreamwarp.eval.policy_adapter import StudentAdapter  # noqa: E402
from dreamwarp.learn.runners.student import load_student  # noqa: E402
from dreamwarp.learn.runners.teacher import load_teacher  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SCRIPT = Path(__file__).parents[2] / "scripts" / "run_onnx_policy.py"
TOL = 1e-5


def _run_script(*args: str) -> str:
    """The script in a fresh interpreter where ``import torch`` / ``warp`` / ``dreamwarp`` fail."""
    boot = ("import runpy, sys\n"
            "for m in ('torch', 'warp', 'dreamwarp', 'newton'):\n    sys.modules[m] = None\n"
            f"sys.argv = ['run_onnx_policy.py', *{list(args)!r}]\n"
            f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')\n")
    proc = subprocess.run([sys.executable, "-c", boot], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_the_script_steps_a_student_as_the_eval_adapter(student_ckpt, tmp_path):
    ckpt = student_ckpt("wm")
    info = export_onnx(ckpt, tmp_path / "policy.onnx")  # the run's filter samples: a noise input
    assert "noise" in info.inputs
    student, model, _ = load_student(ckpt)
    c, r = student.cfg, model.cfg.rssm
    steps, n = 50, 3
    g = torch.Generator().manual_seed(2)
    data = {"image": torch.rand(steps, n, *model.cfg.image_shape, generator=g),
            "proprio": torch.randn(steps, n, c.proprio_dim, generator=g).cumsum(0) * 0.3,
            "goal": torch.randn(steps, n, c.goal_dim, generator=g).cumsum(0) * 0.3,
            "is_first": torch.zeros(steps, n, dtype=torch.bool)}
    data["is_first"][25, 1] = True  # env 1 starts a new episode at step 25
    torch.manual_seed(13)
    data["noise"] = torch.stack([torch.rand(n, r.stoch, r.classes) for _ in range(steps)])
    np.savez(tmp_path / "obs.npz", **{k: v.numpy() for k, v in data.items()})
    out = _run_script(str(info.path), "--inputs", str(tmp_path / "obs.npz"), "--out", str(tmp_path / "act.npz"))
    assert "student policy for SMPL-X (153 DoFs) at 30 Hz" in out and "camera on Pelvis" in out
    got = np.load(tmp_path / "act.npz")
    # the eval adapter on the same stream, drawing the same uniforms from torch's generator
    adapter = StudentAdapter(student, model)
    torch.manual_seed(13)
    adapter.reset(n, c.action_dim, "cpu")
    acts, deters = [], []
    for t in range(steps):
        adapter.episode_start(data["is_first"][t])
        acts.append(adapter.act({k: data[k][t] for k in ("image", "proprio", "goal")}))
        deters.append(adapter.filter.state.deter.clone())
    want = torch.stack(acts).numpy()
    assert got["action"].shape == (steps, n, c.action_dim) and np.abs(got["action"] - want).max() < TOL
    assert np.abs(got["deter"] - torch.stack(deters).numpy()).max() < TOL
    offset, scale = (x.numpy() for x in pd_action_offset_scale())
    assert np.abs(got["pd_target"] - (offset + scale * np.clip(want, -1.0, 1.0))).max() < 1e-4  # rad; scale <= 5
    assert np.abs(want).max() > 0.01


def test_the_script_runs_a_teacher_and_zero_inputs(teacher_ckpt, tmp_path):
    info = export_onnx(teacher_ckpt, tmp_path / "teacher.onnx")
    policy, _ = load_teacher(teacher_ckpt)
    obs = torch.randn(7, 2, policy.obs_dim, generator=torch.Generator().manual_seed(4))
    np.savez(tmp_path / "obs.npz", obs=obs.numpy())
    _run_script(str(info.path), "--inputs", str(tmp_path / "obs.npz"), "--out", str(tmp_path / "act.npz"))
    with torch.no_grad():
        want = policy.mu(obs).numpy()
    assert np.abs(np.load(tmp_path / "act.npz")["action"] - want).max() < TOL
    assert "5 steps x 1 envs" in _run_script(str(info.path))  # no inputs: zero observations
