# SPDX-License-Identifier: MIT
"""Optional per-phase wall-clock timing of an environment step (``dreamwarp bench env --profile``).

Disabled (the default) a phase is a no-op context. Enabled, each phase synchronises the device
before and after, so that its time is the device work of that phase alone (the synchronisation
itself makes the whole step a little slower than unprofiled; the bench reports both).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from typing import ContextManager

import torch
import warp as wp


class PhaseTimer:
    """Accumulates seconds per named phase; ``enabled`` switches it on."""

    def __init__(self, device: torch.device | str, enabled: bool = False) -> None:
        self.device = torch.device(device)
        self.enabled = enabled
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def _sync(self) -> None:
        if self.device.type == "cuda":
            wp.synchronize_device(wp.device_from_torch(self.device))
            torch.cuda.synchronize(self.device)

    @contextmanager
    def _timed(self, name: str) -> Iterator[None]:
        self._sync()
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._sync()
            self.seconds[name] += time.perf_counter() - t0
            self.calls[name] += 1

    def __call__(self, name: str) -> ContextManager[None]:
        return self._timed(name) if self.enabled else nullcontext()

    def reset(self) -> None:
        self.seconds.clear()
        self.calls.clear()

    def mean_ms(self) -> dict[str, float]:
        """Milliseconds per call of each phase."""
        return {k: 1e3 * v / max(self.calls[k], 1) for k, v in self.seconds.items()}

    def per_step_ms(self, steps: int) -> dict[str, float]:
        """Milliseconds of each phase per step over ``steps`` profiled steps (a phase timed in several
        pieces of one step counts all of them, so the values add up to the profiled step)."""
        return {k: 1e3 * v / max(steps, 1) for k, v in self.seconds.items()}
