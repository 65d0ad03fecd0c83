# SPDX-License-Identifier: MIT
"""NaN guard: find worlds whose state became non-finite, put them back into a known state, count
them and keep their last states for debugging, all on the device without a host sync.

Every control step the guard keeps the pre-step generalized state of every world in a ring of
``history`` steps. After the step, a world with any non-finite joint coordinate or velocity is
``bad``: its ring (oldest first) and the non-finite state are copied into ``saved_history`` /
``saved_bad`` and ``saved_step``, the counters grow, and its coordinates and velocities are
overwritten with its fallback (the state of its last reset). The simulator then re-runs forward
kinematics and clears the solver's per-world warm-start buffers for those worlds. Nothing here
branches on device data: the repairs are ``torch.where`` over all worlds. ``last_bad`` tells the
task which worlds were repaired this step (so it can end their episodes); :meth:`dump` (a host
sync, call it when logging) writes the saved states to a file.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch

log = logging.getLogger(__name__)


class NanGuard:
    """Per-world non-finite detection and repair for generalized states [N, C] + [N, D]."""

    def __init__(self, num_worlds: int, coords: int, dofs: int, history: int, device: str | torch.device):
        if history < 1:
            raise ValueError(f"nan history must be >= 1, got {history}")
        n, w = num_worlds, coords + dofs
        self.coords, self.dofs, self.history_len = coords, dofs, history
        nan = float("nan")
        self.history = torch.full((history, n, w), nan, device=device)  # ring of pre-step states
        self._ptr = 0  # host counter: where the next pre-step state goes (no device read)
        self.fallback = torch.zeros(n, w, device=device)  # state a bad world is put back into
        self.saved_history = torch.full((n, history, w), nan, device=device)  # last bad event, oldest first
        self.saved_bad = torch.full((n, w), nan, device=device)  # the non-finite state itself
        self.saved_step = torch.full((n,), -1, dtype=torch.long, device=device)  # control step of that event
        self.count = torch.zeros((), dtype=torch.long, device=device)  # total repairs
        self.world_counts = torch.zeros(n, dtype=torch.long, device=device)  # repairs per world
        self.last_bad = torch.zeros(n, dtype=torch.bool, device=device)  # repaired in the latest check
        self.step_index = torch.zeros((), dtype=torch.long, device=device)

    def set_fallback(self, env_ids: torch.Tensor, joint_q: torch.Tensor, joint_qd: torch.Tensor) -> None:
        """Worlds ``env_ids`` [K] fall back to these rows [K, C], [K, D] from now on."""
        self.fallback.index_copy_(0, env_ids, torch.cat([joint_q, joint_qd], dim=1).to(self.fallback.dtype))

    def set_fallback_where(self, mask: torch.Tensor, joint_q: torch.Tensor, joint_qd: torch.Tensor) -> None:
        """Worlds where ``mask`` [N] is set fall back to these rows [N, C], [N, D] (no host sync)."""
        rows = torch.cat([joint_q, joint_qd], dim=1).to(self.fallback.dtype)
        self.fallback.copy_(torch.where(mask[:, None], rows, self.fallback))

    def record(self, joint_q: torch.Tensor, joint_qd: torch.Tensor) -> None:
        """Keep the pre-step state [N, C], [N, D] in the ring."""
        slot = self.history[self._ptr % self.history_len]
        slot[:, : self.coords].copy_(joint_q)
        slot[:, self.coords :].copy_(joint_qd)
        self._ptr += 1

    def check(self, joint_q: torch.Tensor, joint_qd: torch.Tensor) -> torch.Tensor:
        """Detect, save, count and repair non-finite worlds in place; returns ``last_bad`` [N] bool."""
        bad = ~(torch.isfinite(joint_q).all(dim=1) & torch.isfinite(joint_qd).all(dim=1))
        self.last_bad.copy_(bad)
        # oldest first; a Python-int shift (a list index would be a host-to-device copy)
        ring = torch.roll(self.history, shifts=-(self._ptr % self.history_len), dims=0).transpose(0, 1)  # [N, H, W]
        self.saved_history.copy_(torch.where(bad[:, None, None], ring, self.saved_history))
        now = torch.cat([joint_q, joint_qd], dim=1)
        self.saved_bad.copy_(torch.where(bad[:, None], now, self.saved_bad))
        self.saved_step.copy_(torch.where(bad, self.step_index, self.saved_step))
        self.count.add_(bad.sum())
        self.world_counts.add_(bad.long())
        joint_q.copy_(torch.where(bad[:, None], self.fallback[:, : self.coords], joint_q))
        joint_qd.copy_(torch.where(bad[:, None], self.fallback[:, self.coords :], joint_qd))
        self.step_index.add_(1)
        return self.last_bad

    def report(self) -> dict:
        """Counts as Python numbers (host sync)."""
        worlds = torch.nonzero(self.world_counts).flatten().tolist()
        return {"repairs": int(self.count), "worlds": worlds, "per_world": self.world_counts[worlds].tolist()}

    def dump(self, path: str | Path) -> int:
        """Write the saved states of every world that was ever repaired (host sync); returns how many."""
        ids = torch.nonzero(self.saved_step >= 0).flatten()
        if ids.numel() == 0:
            return 0
        payload = {
            "world": ids.cpu(),
            "step": self.saved_step[ids].cpu(),
            "history": self.saved_history[ids].cpu(),  # [K, H, C + D], oldest first, NaN = not recorded yet
            "bad_state": self.saved_bad[ids].cpu(),  # [K, C + D]
            "coords": self.coords,
            "dofs": self.dofs,
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(payload, path)
        log.warning("NaN guard: saved the last states of %d repaired world(s) to %s", len(ids), path)
        return int(ids.numel())
