# SPDX-License-Identifier: MIT
"""``RUN/pipeline.json``: the pipeline's settings and each stage's status, wall time, env-steps, checkpoint and
metrics, rewritten atomically after every change so that a killed job leaves a readable record.

Per stage: ``status`` pending | running | done | failed | interrupted; ``attempts``; ``wall_s`` (summed over
attempts); ``env_steps`` (simulated control steps x envs; world model: sequence-steps trained on); ``checkpoint``
(the stage's output: a checkpoint file or folder, stored relative to the run folder, so a copied folder resumes
from its own files); ``metrics``; ``budget_s`` and ``hit_budget`` (the stage
stopped at its time limit); ``error`` (the last failure, one line).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dreamwarp.errors import UserError
from dreamwarp.pipeline.presets import STAGES

STATE_NAME = "pipeline.json"
VERSION = 1
STATUSES = ("pending", "running", "done", "failed", "interrupted")


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


@dataclass
class StageRecord:
    status: str = "pending"
    attempts: int = 0
    wall_s: float = 0.0
    env_steps: int = 0
    checkpoint: str | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    budget_s: float | None = None
    hit_budget: bool = False
    error: str | None = None
    started: str | None = None
    finished: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> StageRecord:
        unknown = set(d) - set(cls().__dict__)
        if unknown or d.get("status") not in STATUSES:
            raise UserError(f"{where}: not a pipeline stage record (unknown keys {sorted(unknown)}, status {d.get('status')!r})")
        return cls(**d)


@dataclass
class PipelineState:
    """The content of pipeline.json (see the module docstring)."""

    path: Path
    settings: dict[str, Any]
    stages: dict[str, StageRecord]

    @classmethod
    def new(cls, run: Path, settings: dict[str, Any]) -> PipelineState:
        return cls(run / STATE_NAME, settings, {s: StageRecord() for s in STAGES})

    @classmethod
    def load(cls, run: Path) -> PipelineState:
        path = run / STATE_NAME
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError as e:
            raise UserError(f"{path}: missing (--resume continues a pipeline run folder)") from e
        except json.JSONDecodeError as e:
            raise UserError(f"{path}: malformed JSON ({e})") from e
        if not isinstance(d, dict) or d.get("version") != VERSION or set(d.get("stages", {})) != set(STAGES):
            raise UserError(f"{path}: not a version-{VERSION} pipeline record with the stages {', '.join(STAGES)}")
        stages = {s: StageRecord.from_dict(d["stages"][s], f"{path} stage {s}") for s in STAGES}
        for r in stages.values():  # relative to the run folder (an older record's absolute path is read as it is)
            if r.checkpoint is not None and not Path(r.checkpoint).is_absolute():
                r.checkpoint = str(run.absolute() / r.checkpoint)
        return cls(path, d["settings"], stages)

    def _stored(self, r: StageRecord) -> dict[str, Any]:
        """A stage record as pipeline.json holds it: its output path relative to the run folder when inside it, so a
        copied or moved run folder resumes from its own files, never from the original's."""
        d = r.to_dict()
        if r.checkpoint is not None:
            run, p = self.path.parent.absolute(), Path(r.checkpoint).absolute()
            if p == run or run in p.parents:
                d["checkpoint"] = p.relative_to(run).as_posix() or "."
        return d

    def save(self) -> None:
        payload = {"version": VERSION, "settings": self.settings, "stages": {s: self._stored(r) for s, r in self.stages.items()}}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w") as f:
            f.write(json.dumps(payload, indent=2) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def start(self, stage: str, budget_s: float | None) -> StageRecord:
        r = self.stages[stage]
        r.status, r.attempts, r.budget_s, r.error, r.started, r.finished = "running", r.attempts + 1, budget_s, None, _now(), None
        self.save()
        return r

    def end(self, stage: str, status: str, wall_s: float, *, error: str | None = None) -> StageRecord:
        r = self.stages[stage]
        r.status, r.wall_s, r.error, r.finished = status, r.wall_s + wall_s, error, _now()
        self.save()
        return r
