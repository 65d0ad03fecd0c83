# SPDX-License-Identifier: MIT
"""The best checkpoint of a student run by its episode return (``model_best.pt``, as DreamMimic saves its student).

:class:`BestCheckpointRunner` is the :class:`~dreamwarp.learn.runners.on_policy.OnPolicyRunner` of a student run: after
every iteration whose rollout ended at least one student-driven episode, a mean student episode return above the
best so far writes ``model_best.pt`` (a full checkpoint, the format of ``model_<it>.pt``: ``eval``, ``view`` and the
pipeline take it as they take those) and ``model_best.json`` (iteration, metric, value, episodes) beside the periodic
checkpoints. A resumed run reads the best value back from ``model_best.json``, so it is only replaced by a better one.
``latest_checkpoint`` and ``--resume`` never pick it (its name has no iteration number).

The metric is ``student/episode_return`` of :meth:`StudentDistillation.update` (the mean return of the student-driven
episodes that ended in the iteration; teacher-driven episodes say nothing about the student); iterations in which no
student-driven episode ended are skipped, and so are those the runner does not log (``RunnerConfig.log_every`` K > 1:
only every K-th is compared). Under torchrun rank 0 decides from its own envs (it alone writes files).
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

from dreamwarp.learn.runners.on_policy import OnPolicyRunner

log = logging.getLogger(__name__)

BEST_CHECKPOINT = "model_best.pt"
BEST_META = "model_best.json"
BEST_METRIC = "loss/student/episode_return"  # the runner's key of StudentDistillation.update's student/episode_return
BEST_COUNT = "loss/student/episodes"  # student-driven episodes that ended in the iteration


def read_best(folder: str | Path) -> dict[str, Any] | None:
    """``model_best.json`` of a run folder ({"iteration", "metric", "value", "episodes"}), None when absent."""
    path = Path(folder) / BEST_META
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        log.warning("%s: unreadable; the next iteration's student return starts a new best", path)
        return None


def best_checkpoint(folder: str | Path) -> Path | None:
    """``folder/model_best.pt`` when it exists, else None."""
    path = Path(folder) / BEST_CHECKPOINT
    return path if path.is_file() else None


class BestCheckpointRunner(OnPolicyRunner):
    """An :class:`OnPolicyRunner` that also keeps ``model_best.pt`` by ``metric`` (see the module docstring)."""

    def __init__(self, *args: Any, metric: str = BEST_METRIC, count: str = BEST_COUNT, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.best_metric, self.best_count = metric, count
        saved = read_best(self.log_dir) if self.log_dir is not None else None
        self.best: float | None = float(saved["value"]) if saved is not None else None

    def _log(self, stats: dict[str, float]) -> None:
        super()._log(stats)
        self._keep_best(stats)

    def _keep_best(self, stats: dict[str, float]) -> None:
        """Save model_best.pt when this iteration's metric beats the best so far (episodes ended > 0)."""
        value, episodes = stats.get(self.best_metric), stats.get(self.best_count, 0.0)
        if self.log_dir is None or value is None or episodes < 1 or not math.isfinite(value):
            return
        if self.best is not None and value <= self.best:
            return
        self.save(self.log_dir / BEST_CHECKPOINT)
        meta = {"iteration": self.iteration, "metric": self.best_metric.removeprefix("loss/"), "value": value,
                "episodes": episodes}
        tmp = self.log_dir / (BEST_META + ".tmp")
        tmp.write_text(json.dumps(meta, indent=2) + "\n")
        os.replace(tmp, self.log_dir / BEST_META)
        log.info("iteration %d: student episode return %.4g (best so far): saved %s", self.iteration, value,
                 BEST_CHECKPOINT)
        self.best = value
