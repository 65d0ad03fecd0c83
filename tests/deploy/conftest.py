# SPDX-License-Identifier: MIT
"""The deploy tests need the ``deploy`` extra (onnx, onnxruntime): each module skips with that reason without it
(``pytest.importorskip``).
Fixtures: tiny teacher and student checkpoints made without training (module ``students``) and their ONNX exports,
once per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the helper module ``students`` (import-mode=importlib)

@pytest.fixture(scope="session")
def student_ckpt(tmp_path_factory):
    """``student_ckpt(features="wm", seed=0, **settings)``: an untrained tiny student run's checkpoint (made once per
    arguments; settings: ``robot``, ``assets``, ``goal_mode`` of students.student_config)."""
    from students import make_student_run

    made: dict = {}

    def get(features: str = "wm", seed: int = 0, **settings) -> Path:
        key = (features, seed, tuple(sorted(settings.items())))
        if key not in made:
            made[key] = make_student_run(tmp_path_factory.mktemp(f"student_{features}_{seed}"), features, seed, **settings)
        return made[key]

    return get


@pytest.fixture(scope="session")
def teacher_ckpt(tmp_path_factory) -> Path:
    """An untrained tiny teacher checkpoint (the tiny preset's network, box task) with non-trivial normaliser statistics."""
    from students import make_teacher_run

    return make_teacher_run(tmp_path_factory.mktemp("teacher"))
