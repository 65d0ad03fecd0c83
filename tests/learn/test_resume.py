# SPDX-License-Identifier: MIT
"""Exact resumption on the real task: HoiEnv's state_dict round trip, and a train-teacher run killed
with SIGKILL mid-way and resumed from its last checkpoint, compared tensor for tensor with a run that
was never interrupted (CPU, tiny sizes)."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.learn.runners.checkpoint import load_checkpoint
from dreamwarp.tasks.terminations import TerminationConfig

# train-teacher with the tiny preset shrunk to 2 envs x 4 steps, one checkpoint per iteration
_TINY_CLI = """
import dataclasses, sys
import dreamwarp.learn.runners.teacher_presets as presets
p = presets.PRESETS["tiny"]
presets.PRESETS["tiny"] = dataclasses.replace(p, num_envs=2, save_interval=1,
                                              ppo=dataclasses.replace(p.ppo, horizon=4, minibatch_size=8, mini_epochs=1))
from dreamwarp.cli import main
sys.exit(main(["train-teacher", "--object", "box", *sys.argv[1:]]))
"""


def _box_env(camera: bool) -> HoiEnv:
    clips = [c for c in load_clips(None).clips if c.object_name == "box"]
    # rollouts of 6 steps: episodes end (RSI draws, PSI updates, camera jitter redraws) inside the compared steps
    cfg = HoiEnvConfig(num_envs=2, object_name="box", camera=camera, groups=("teacher", "proprio"),
                       terminations=TerminationConfig(rollout_length=6))
    return HoiEnv(cfg, clips)


def _steps(env: HoiEnv, actions: list[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
    out = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append({**{f"obs/{k}": v.clone() for k, v in obs.items()}, "reward": r.clone(), "terminated": term.clone(),
                    "truncated": trunc.clone(), "clip": info["clip"], "joint_q": env.sim.state.raw_joint_q.clone()})
    return out


def test_env_state_dict_round_trips_into_a_fresh_env(one_torch_thread):
    """Step, save (through torch.save, as a checkpoint does), step K more; a fresh env restored from the
    save steps those K steps identically, camera images and auto-resets included. Small actions, as a
    fresh policy gives: there the solver's warm start decides the last bits (it was lost before)."""
    g = torch.Generator().manual_seed(3)
    actions = [0.05 * torch.randn(2, 153, generator=g) for _ in range(10)]
    env = _box_env(camera=True)
    env.reset()
    _steps(env, actions[:3])
    assert env.sim.solver.mjw_data.qacc_warmstart.numpy().any()  # mid-episode: the solver has a warm start to lose
    buf = io.BytesIO()
    torch.save(env.state_dict(), buf)
    straight = _steps(env, actions[3:])

    fresh = _box_env(camera=True)
    buf.seek(0)
    fresh.load_state_dict(torch.load(buf, weights_only=False))
    resumed = _steps(fresh, actions[3:])
    assert any(bool((s["terminated"] | s["truncated"]).any()) for s in straight)  # resets happened in between
    for k, (a, b) in enumerate(zip(straight, resumed)):
        for name in a:
            assert torch.equal(a[name], b[name]), f"step {k}: {name} differs by {(a[name].double() - b[name].double()).abs().max()}"


def _flat(x, prefix: str = "") -> dict[str, object]:
    if isinstance(x, dict):
        return {k: v for key, val in x.items() for k, v in _flat(val, f"{prefix}/{key}").items()}
    if isinstance(x, (list, tuple)):
        return {k: v for i, val in enumerate(x) for k, v in _flat(val, f"{prefix}/{i}").items()}
    return {prefix: x}


def _same(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    if hasattr(a, "shape"):  # numpy arrays of the RNG state
        return bool((a == b).all())
    return a == b


@pytest.mark.long  # three train-teacher processes, minutes on 2 cores: pytest -m long (the signal-and-resume
# exactness of test_interrupt stays in the default run)
def test_killed_run_resumes_bit_exactly(tmp_path):
    """kill -9 a train-teacher run once model_000002 exists, resume it to iteration 3: its model_000003
    (weights, optimiser moments, normaliser, env and simulator state, RNGs) equals an uninterrupted run's."""
    script = tmp_path / "tiny_cli.py"
    script.write_text(_TINY_CLI)
    env = {**os.environ, "CI": "1", "OMP_NUM_THREADS": "1"}

    def cli(*args: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, str(script), *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)

    whole, part = tmp_path / "whole", tmp_path / "part"
    straight = cli("--out", str(whole), "--iterations", "3")
    killed = cli("--out", str(part), "--iterations", "1000")
    t0 = time.monotonic()
    while not (part / "model_000002.pt").exists():
        assert killed.poll() is None, killed.stdout.read().decode()[-3000:]
        assert time.monotonic() - t0 < 600, "the run to be killed never wrote model_000002.pt"
        time.sleep(0.05)
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    (part / "model_000003.pt").unlink(missing_ok=True)  # in case iteration 3 was saved before the kill landed
    resumed = cli("--out", str(part), "--iterations", "3", "--resume")
    out_r = resumed.communicate()[0].decode()
    out_s = straight.communicate()[0].decode()
    assert straight.returncode == 0, out_s[-3000:]
    assert resumed.returncode == 0, out_r[-3000:]
    assert "iteration 2" in out_r

    a = _flat(load_checkpoint(whole / "model_000003.pt"))
    b = _flat(load_checkpoint(part / "model_000003.pt"))
    assert a.keys() == b.keys()
    compared = [k for k in a if not k.startswith("/config")]
    differ = [k for k in compared if not _same(a[k], b[k])]
    assert not differ, differ[:20]
    assert any(k.startswith("/env/sim/solver/qacc_warmstart") for k in compared)
    assert any(k.startswith("/algorithm/policy/actor") for k in compared) and len(compared) > 100
    # the runs did learn something between their checkpoints (the comparison can fail)
    two = _flat(load_checkpoint(whole / "model_000002.pt"))
    assert not _same(two["/algorithm/policy/actor.0.weight"], a["/algorithm/policy/actor.0.weight"])
