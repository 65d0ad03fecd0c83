# SPDX-License-Identifier: MIT
"""Training in a USD stage the user authored (docs/simulator.md#usd-scenes): a box moved and made heavier in the stage is the
box the simulator builds, one PPO iteration trains in it, and the run config keeps the stage's absolute path."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from dreamwarp.learn.runners.teacher import train_teacher

pytestmark = pytest.mark.slow  # one tiny PPO iteration (a simulator build, 4 env steps, an update)

PLACE = (0.6, -0.4, 0.25)  # the default stage stands the box at (1.0, 0.0, 0.151)
MASS = 12.5  # kg; the default is density 200 x 0.036 m^3 = 7.2 kg


def _moved_heavy_box(path: Path) -> Path:
    from pxr import Gf, UsdPhysics

    from dreamwarp.sim.scene_usd import author_scene, write_stage

    stage = author_scene("box")
    obj = stage.GetPrimAtPath("/World/object")
    obj.GetAttribute("xformOp:translate").Set(Gf.Vec3d(*PLACE))
    UsdPhysics.MassAPI(obj).CreateMassAttr(MASS)  # an explicit mass wins over the density
    return write_stage(stage, path)


def test_one_iteration_in_an_authored_stage(tmp_path, tiny_teacher_config, monkeypatch):
    scene = _moved_heavy_box(tmp_path / "stages" / "moved_heavy_box.usda")
    monkeypatch.chdir(tmp_path)
    cfg = tiny_teacher_config("box", iterations=1, scene=str(scene))
    runner = train_teacher(cfg, tmp_path / "run")
    sim = runner.env.sim
    assert Path(sim.scene_source) == scene
    assert sim.layout.object_start_pos == pytest.approx(PLACE, abs=1e-6)
    assert sim.default_state.obj_pos[0].tolist() == pytest.approx(PLACE, abs=1e-6)
    assert sim.object_base_mass.tolist() == pytest.approx([MASS] * sim.num_worlds, rel=1e-6)
    assert runner.iteration == 1 and (tmp_path / "run" / "model_000001.pt").is_file()
    assert json.loads((tmp_path / "run" / "config.json").read_text())["scene"] == str(scene)


def test_the_flag_stores_the_scene_absolute(tmp_path, monkeypatch):
    from dreamwarp import cli
    from dreamwarp.commands.train_teacher import run_config

    monkeypatch.chdir(tmp_path)
    args = cli.build_parser().parse_args(["train-teacher", "--out", "r", "--scene", os.path.join("stages", "s.usda")])
    assert run_config(args).scene == str(tmp_path / "stages" / "s.usda")
    args = cli.build_parser().parse_args(["eval", "r", "--scene", "s.usda"])
    assert args.scene == "s.usda"
