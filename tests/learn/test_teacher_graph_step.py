# SPDX-License-Identifier: MIT
"""``train-teacher --graph-step``: the run trains through the whole-step path (static buffers; on CUDA one graph) and
learns exactly what the plain run learns, and the flag is not a setting of the run."""

from __future__ import annotations

import json

import pytest
import torch

from dreamwarp.cli import main
from dreamwarp.learn.runners.checkpoint import load_checkpoint
from dreamwarp.learn.runners.teacher import train_teacher

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.slow]


def test_graph_step_run_learns_what_the_plain_run_learns(tiny_teacher_config, tmp_path):
    cfg = tiny_teacher_config("box", iterations=2)
    plain = train_teacher(cfg, tmp_path / "plain")
    graph = train_teacher(cfg, tmp_path / "graph", graph_step=True)
    assert plain.env.graph_step is None and graph.env.graph_step is not None
    a = load_checkpoint(tmp_path / "plain" / "model_000002.pt", map_location="cpu")["algorithm"]["policy"]
    b = load_checkpoint(tmp_path / "graph" / "model_000002.pt", map_location="cpu")["algorithm"]["policy"]
    for k in a:
        assert torch.allclose(a[k].double(), b[k].double(), rtol=1e-5, atol=1e-6), k
    assert json.loads((tmp_path / "graph" / "config.json").read_text()) == json.loads(
        (tmp_path / "plain" / "config.json").read_text())  # not saved with the run


def test_cli_flag(tmp_path, capsys):
    assert main(["train-teacher", "--out", str(tmp_path / "r"), "--object", "box", "--num-envs", "8", "--iterations", "1",
                 "--graph-step", "--save-interval", "1"]) == 0
    assert (tmp_path / "r" / "model_000001.pt").is_file()
