# SPDX-License-Identifier: MIT
"""SIGINT / SIGTERM as a request to stop a training loop at the next step boundary, save and return.

    with StopSignals() as stop:
        while step < total:
            train_step()
            if stop.received(device):
                break          # then save; stop.name is "SIGINT" or "SIGTERM"

The first signal sets a flag (logged once); a second one gets the previous handler's behaviour (Python's
KeyboardInterrupt for SIGINT: stop at once). Outside the main thread the handlers are not installed.
Under torchrun :meth:`StopSignals.received` all-reduces the flag, so every rank stops at the same step.
"""

from __future__ import annotations

import logging
import signal
import threading
from typing import Any

import torch

log = logging.getLogger(__name__)

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """Context manager: while inside, SIGINT / SIGTERM set :attr:`name` instead of stopping the process."""

    def __init__(self) -> None:
        self.name: str | None = None  # the first stop signal received, e.g. "SIGINT"
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.getsignal(s) for s in SIGNALS}
            for s in SIGNALS:
                signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous = {}

    def _handler(self, signum: int, frame: Any) -> None:
        self.name = signal.Signals(signum).name
        for s, h in self._previous.items():
            signal.signal(s, h)  # a second signal acts at once
        log.warning("%s received: finishing this step, then saving and stopping (send it again to stop at once)", self.name)

    def received(self, device: torch.device | str = "cpu") -> bool:
        """Whether a stop signal arrived (on any rank under torchrun: one small all-reduce)."""
        flag = self.name is not None
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            t = torch.tensor([float(flag)], device=device)
            torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
            if float(t.item()) > 0 and self.name is None:
                self.name = "SIGTERM"  # another rank's signal (torchrun forwards SIGTERM / SIGINT to every rank)
            flag = float(t.item()) > 0
        return flag
