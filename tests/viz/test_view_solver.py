# SPDX-License-Identifier: MIT
"""``dreamwarp view CKPT --solver NAME``: the rollout recorded under another Newton solver says which one it ran."""

from __future__ import annotations

import numpy as np
import pytest

from dreamwarp.cli import main
from dreamwarp.viz import rerun_log as rl
from dreamwarp.viz.rollout_view import simulation_text


def test_simulation_text_lists_every_setting():
    assert simulation_text({"solver": "steel", "substeps": 4}) == "- solver: steel\n- substeps: 4\n"


@pytest.mark.slow
def test_view_under_mujoco_cpu_records_the_solver(tiny_teacher_run, tmp_path, capsys):
    out = tmp_path / "cpu.rrd"
    assert main(["view", str(tiny_teacher_run), "--solver", "mujoco_cpu", "--steps", "3", "--no-ig", "--no-camera",
                 "--out", str(out)]) == 0
    msg = capsys.readouterr().out
    assert "solver mujoco_cpu" in msg and "1 env(s), 3 steps" in msg
    data = rl.read_rrd(out)
    text = data["/simulation"].static["TextDocument:text"][0]
    assert "- solver: mujoco_cpu" in text and "- substeps: 4" in text
    pelvis, poses = data["/world/env_0/humanoid/Pelvis"].temporal["Transform3D:translation"]
    assert pelvis.tolist() == [0, 1, 2, 3] and np.isfinite(np.asarray(poses[-1])).all()


@pytest.mark.slow
def test_view_of_two_clips_under_a_one_world_solver_is_one_error_line(tiny_teacher_run, tmp_path, capsys):
    from dreamwarp.learn.runners.teacher import load_teacher, select_clips

    names = [c.name for c in select_clips(load_teacher(tiny_teacher_run / "model_000001.pt")[1])][:2]
    out = tmp_path / "two.rrd"
    code = main(["view", str(tiny_teacher_run), "--solver", "mujoco_cpu", "--clip", names[0], "--clip", names[1],
                 "--steps", "2", "--no-camera", "--out", str(out)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert code == 2 and len(err) == 1 and "'mujoco_cpu'" in err[0] and "one world only" in err[0]
    assert not out.exists() and not list(tmp_path.glob(".*partial*"))
