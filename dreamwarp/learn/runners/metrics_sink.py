# SPDX-License-Identifier: MIT
"""One logging sink for every training run: scalars go to ``metrics.jsonl`` and to TensorBoard events.

``metrics.jsonl`` gets one JSON object per :meth:`MetricsSink.log` call, ``{step_key: step, name: value, ...}``
(appended, so a resumed run continues the file), flushed every call so a killed job keeps what it logged.
TensorBoard events (``events.out.tfevents.*``) hold the same scalars. Without the tensorboard package
(the GPU machine may lack it) the sink writes metrics.jsonl only, after one warning per process.

    with MetricsSink(run_dir, step_key="iteration") as sink:
        sink.log(it, {"loss/value": 0.3, "episode/return": 12.0})
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

log = logging.getLogger(__name__)

METRICS_NAME = "metrics.jsonl"
_warned_no_tensorboard = False


def _summary_writer(folder: Path) -> Any | None:
    """A TensorBoard SummaryWriter on ``folder``, or None (with one warning per process) without tensorboard."""
    global _warned_no_tensorboard
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as e:  # torch's module imports the tensorboard package
        if not _warned_no_tensorboard:
            log.warning("TensorBoard events are not written (%s): scalars go to %s only", e, METRICS_NAME)
            _warned_no_tensorboard = True
        return None
    return SummaryWriter(log_dir=str(folder))


class MetricsSink:
    """Scalars of a run to ``folder/metrics.jsonl`` and (``tensorboard``) TensorBoard events in ``folder``.

    Args:
        folder: the run folder (created on the first write).
        tensorboard: also write TensorBoard events (when the package is installed).
        jsonl: write metrics.jsonl.
        step_key: name of the step in each metrics.jsonl line ("iteration" for policy runs, "step" for the
            world model).
    """

    def __init__(self, folder: str | Path, *, tensorboard: bool = True, jsonl: bool = True, step_key: str = "step") -> None:
        self.folder = Path(folder)
        self.tensorboard, self.jsonl, self.step_key = tensorboard, jsonl, step_key
        self._file: IO[str] | None = None
        self._writer: Any | None = None
        self._writer_tried = False

    @property
    def path(self) -> Path:
        """The metrics.jsonl file."""
        return self.folder / METRICS_NAME

    def log(self, step: int, scalars: Mapping[str, float]) -> None:
        """Write ``scalars`` (host numbers) at ``step``: one metrics.jsonl line and one TensorBoard scalar each.
        Non-finite values are written as they are (JSON ``NaN`` / ``Infinity``, as Python's json reads them)."""
        values = {k: float(v) for k, v in scalars.items()}
        if self.jsonl:
            if self._file is None:
                self.folder.mkdir(parents=True, exist_ok=True)
                self._file = open(self.path, "a")  # noqa: SIM115 - kept open for the run, closed by close()
            self._file.write(json.dumps({self.step_key: int(step), **values}) + "\n")
            self._file.flush()
        if self.tensorboard and not self._writer_tried:
            self._writer_tried = True
            self.folder.mkdir(parents=True, exist_ok=True)
            self._writer = _summary_writer(self.folder)
        if self._writer is not None:
            for k, v in values.items():
                self._writer.add_scalar(k, v, int(step))

    def drop_after(self, step: int) -> int:
        """A resume from ``step``: remove the metrics.jsonl lines of later steps (logged after the checkpoint it
        continues from: a fallback past a corrupt checkpoint, a kill between a log and a save), so the resumed run
        does not repeat them; the file is replaced atomically. Returns how many lines went."""
        if not self.jsonl or not self.path.is_file():
            return 0
        self.close()
        lines = [ln for ln in self.path.read_text().splitlines() if ln.strip()]
        keep = []
        for ln in lines:
            try:
                if int(json.loads(ln).get(self.step_key, step)) > step:
                    continue
            except (ValueError, TypeError, AttributeError):  # a torn last line of a killed run
                continue
            keep.append(ln)
        if len(keep) < len(lines):
            tmp = self.path.with_name(self.path.name + ".tmp")
            tmp.write_text("".join(ln + "\n" for ln in keep))
            os.replace(tmp, self.path)
            log.info("%s: dropped %d line(s) after %s %d, the step this resume continues from", self.path,
                     len(lines) - len(keep), self.step_key, step)
        return len(lines) - len(keep)

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Flush and close both outputs (a later :meth:`log` opens them again)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._writer_tried = False

    def __enter__(self) -> MetricsSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def read_metrics(folder: str | Path) -> list[dict[str, float]]:
    """Every line of a run's metrics.jsonl (empty when there is none)."""
    path = Path(folder) / METRICS_NAME
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

