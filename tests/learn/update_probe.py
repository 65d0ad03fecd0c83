# SPDX-License-Identifier: MIT
"""Did an update learn? The loss of a student update re-evaluated on its own fixed batch before and after the policy's
mini-epochs, and how far the weights moved: the "trains" tests' evidence beyond finite losses.

:class:`UpdateProbe` hooks one :class:`~dreamwarp.learn.algorithms.student_distillation.StudentDistillation`'s rollout
storage: when the update asks the storage for its minibatches (c_RL of the iteration already set, no gradient step
yet) it evaluates ``minibatch_loss`` on the whole stored batch; when the update clears the storage (every policy step
taken, the observation normaliser and the world model not yet updated) it evaluates the same loss on the same batch
again. Dropout draws the same masks both times (a forked, seeded RNG), so the two numbers differ only by the weights.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch


def snapshot(module: torch.nn.Module) -> list[torch.Tensor]:
    """Copies of a module's parameters."""
    return [p.detach().clone() for p in module.parameters()]


def largest_change(module: torch.nn.Module, before: list[torch.Tensor]) -> float:
    """max |theta - theta_before| over a module's parameters (0.0: nothing moved)."""
    return max(float((p.detach() - b).abs().max()) for p, b in zip(module.parameters(), before))


class UpdateProbe:
    """The student loss on the update's full stored batch, before and after each update (``before``, ``after``:
    one float per update)."""

    def __init__(self, alg) -> None:
        self.alg = alg
        self.before: list[float] = []
        self.after: list[float] = []
        self.parts_before: list[dict[str, float]] = []  # the loss's parts (action_loss, critic_loss, ...)
        self.parts_after: list[dict[str, float]] = []
        st = alg.storage
        self._minibatches, self._clear = st.minibatches, st.clear
        self._batch: dict[str, torch.Tensor] | None = None
        st.minibatches = self._on_minibatches
        st.clear = self._on_clear

    def _full_batch(self) -> dict[str, torch.Tensor]:
        st = self.alg.storage
        total = st.horizon * st.num_envs
        return {k: v.reshape((total,) + v.shape[2:]).clone() for k, v in st.data.items()}

    def _loss(self, batch: dict[str, torch.Tensor], parts: list[dict[str, float]]) -> float:
        # batch norms' running statistics stay as they were
        buffers = [(b, b.clone()) for b in self.alg.policy.buffers()]
        with torch.random.fork_rng(), torch.no_grad():  # the training's random streams stay untouched
            torch.manual_seed(0)  # the same dropout masks before and after
            loss, stats = self.alg.minibatch_loss(batch)
            for b, saved in buffers:
                b.copy_(saved)
        parts.append({k: float(v) for k, v in stats.items()})
        return float(loss)

    def _on_minibatches(self, minibatch_size: int, epochs: int,
                        generator: torch.Generator | None = None) -> Iterator[dict[str, torch.Tensor]]:
        self._batch = self._full_batch()
        self.before.append(self._loss(self._batch, self.parts_before))
        return self._minibatches(minibatch_size, epochs, generator)

    def _on_clear(self) -> None:
        if self._batch is not None:
            self.after.append(self._loss(self._batch, self.parts_after))
            self._batch = None
        self._clear()
