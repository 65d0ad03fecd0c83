# SPDX-License-Identifier: MIT
"""A HoiEnv control step at fixed addresses, captured whole in one CUDA graph (``HoiEnvConfig.graph_step``).

:meth:`HoiEnv.step` builds new tensors for its state (``clip``, ``progress``, the previous state, the hand-contact
counters, ...) and its outputs every call. A CUDA graph replays fixed addresses, so :class:`GraphStep` runs the same
step with

* static inputs: the actions (and the PSI-eligible mask) are copied into buffers the graph reads;
* carried state: every tensor attribute of the env and of its state holders (hand counter, PSI buffer, NaN guard,
  camera) and every field of the previous state gets one static tensor; a step that rebinds one copies the new value
  into it and binds it back (inside the step, so the graph records the copies), and a value rebound between steps
  (``reset``, ``set_clips``, ``load_state_dict``, a step with ``auto_reset=False``) is copied in before the next one;
* static outputs: observations, reward, terminations and ``info`` are copied into buffers that every step overwrites;
  the caller gets copies of them, so what it keeps (PPO keeps the observation it acted on until the step's
  transition is stored) is not changed by the next step, as with the plain step. ``state_dict()`` returns the static
  state tensors themselves, which a checkpoint saves at once.

On CUDA the first ``warmup`` steps run eagerly on a side stream (kernel loads, torch.compile, the caching
allocator), the next is captured (torch part, task kernels and the physics: the simulator records its substeps into
the capture instead of launching its own Warp graph, which CUDA refuses inside a capture) and replayed, later steps
are one ``CUDAGraph.replay()``. On the CPU (and after a capture that failed, logged once) the same static-buffer
path runs eagerly: the same numbers as the plain step (tests/env/test_graph_step.py).

Not carried through a replay: Python-side counters. ``sim.step_count`` is advanced by the wrapper; the NaN guard's
ring position is a host integer frozen at capture, so its pre-step history (a diagnostic) keeps one slot; detection,
repair, counts and the saved bad state are device tensors and work as eager.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import torch

from dreamwarp.tasks.state_types import BodyState

if TYPE_CHECKING:
    from dreamwarp.env.hoi_env import HoiEnv

log = logging.getLogger(__name__)

StepOut = tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]


def _clone_tree(x: Any) -> Any:
    if isinstance(x, torch.Tensor):
        return x.clone()
    if isinstance(x, dict):
        return {k: _clone_tree(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return type(x)(_clone_tree(v) for v in x)
    return x


def _copy_tree(dst: Any, src: Any, where: str = "out") -> None:
    """Copy ``src`` into the static buffers ``dst`` of the same structure (tensors, dicts, tuples)."""
    if isinstance(dst, torch.Tensor):
        if not isinstance(src, torch.Tensor) or src.shape != dst.shape:
            raise RuntimeError(f"graph step: {where} changed shape or type between steps ({getattr(src, 'shape', type(src))} vs {tuple(dst.shape)})")
        dst.copy_(src)
    elif isinstance(dst, dict):
        if list(dst) != list(src):
            raise RuntimeError(f"graph step: the keys of {where} changed between steps ({list(src)} vs {list(dst)})")
        for k in dst:
            _copy_tree(dst[k], src[k], f"{where}[{k!r}]")
    elif isinstance(dst, (tuple, list)):
        for i, (d, s) in enumerate(zip(dst, src, strict=True)):
            _copy_tree(d, s, f"{where}[{i}]")


class GraphStep:
    """``env.step`` with fixed input, state and output addresses; captured in one CUDA graph on CUDA (see the module
    docstring). ``graph`` is the captured ``torch.cuda.CUDAGraph`` (None before capture and on the CPU), ``failed``
    the capture error when capture failed (the step then runs eagerly)."""

    def __init__(self, env: HoiEnv, warmup: int = 2) -> None:
        self.env = env
        self.warmup = warmup
        self.cuda = env.device.type == "cuda"
        self.calls = 0
        self.inside = False  # HoiEnv.step runs the plain step while set
        self.graph: Any = None
        self.failed: str | None = None
        self.actions: torch.Tensor | None = None
        self.eligible: torch.Tensor | None = None
        self.out: StepOut | None = None
        self._state: list[tuple[object, str, torch.Tensor]] = []
        self._prev: BodyState | None = None
        self._stream = torch.cuda.Stream(device=env.device) if self.cuda else None

    # ------------------------------------------------------------------ carried state
    def _holders(self) -> list[object]:
        env = self.env
        return [o for o in (env, env.hand_counter, env.psi, env.sim.nan_guard, env.camera) if o is not None]

    def _bind_state(self) -> None:
        """Take the tensor attributes of the env's state holders as the static state (first call). The env's own
        bookkeeping, the hand counters and the previous state are copied first (``load_state_dict`` may have bound
        the caller's tensors, which the static path then writes in place); the other holders' tensors are bound as
        they are (some are views of Warp arrays that their kernels write)."""
        owned = (self.env, self.env.hand_counter)
        self._state = []
        for o in self._holders():
            for k, v in vars(o).items():
                if isinstance(v, torch.Tensor):
                    if any(o is x for x in owned):
                        v = v.clone()
                        setattr(o, k, v)
                    self._state.append((o, k, v))
        self.env.prev = self._prev = self.env.prev.clone()

    def _carry(self) -> None:
        """Copy every rebound state tensor into its static one and bind the static one back."""
        for owner, name, static in self._state:
            cur = getattr(owner, name)
            if cur is not static:
                static.copy_(cur)
                setattr(owner, name, static)
        prev, static_prev = self.env.prev, self._prev
        if prev is not static_prev:
            for k in static_prev.__dataclass_fields__:
                getattr(static_prev, k).copy_(getattr(prev, k))
            self.env.prev = static_prev

    def _rebind(self) -> None:
        """Bind the static state back without copying (after a capture that executed nothing)."""
        for owner, name, static in self._state:
            setattr(owner, name, static)
        self.env.prev = self._prev

    # ------------------------------------------------------------------ the step
    def _body(self) -> None:
        """The plain step on the static inputs, its state carried and its outputs copied into the static outputs."""
        self.inside = True
        try:
            out = self.env.step(self.actions, psi_eligible=self.eligible)
        finally:
            self.inside = False
        self._carry()
        if self.out is None:
            self.out = _clone_tree(out)
        else:
            _copy_tree(self.out, out)

    def _capture(self) -> None:
        env, sim = self.env, self.env.sim
        graph = torch.cuda.CUDAGraph()
        for gen in (env.generator, getattr(env.camera, "_generator", None)):
            if gen is not None:
                graph.register_generator_state(gen)  # the env's reset and camera draws advance on every replay
        counters = (sim.step_count, getattr(sim.nan_guard, "_ptr", None))
        timer_on, env.timer.enabled = env.timer.enabled, False  # phase timing synchronises: not inside a capture
        sim.external_capture = True
        try:
            with torch.cuda.graph(graph, stream=self._stream):
                self._body()
        finally:
            sim.external_capture = False
            env.timer.enabled = timer_on
            sim.step_count = counters[0]
            if counters[1] is not None:
                sim.nan_guard._ptr = counters[1]
        self.graph = graph

    def __call__(self, actions: torch.Tensor, psi_eligible: torch.Tensor | None = None) -> StepOut:
        env = self.env
        if self.actions is None:
            self.actions = torch.empty_like(actions)
            self.eligible = None if psi_eligible is None else torch.empty_like(psi_eligible)
            self._bind_state()
        if (psi_eligible is None) != (self.eligible is None):
            raise ValueError("graph step: psi_eligible must be given on every step or on none (HoiEnvConfig.graph_step)")
        self._carry()
        self.actions.copy_(actions)
        if psi_eligible is not None:
            self.eligible.copy_(psi_eligible)
        if not self.cuda or self.failed is not None:
            self._body()
        elif self.graph is not None:
            with env.timer("graph_step"):
                self.graph.replay()
            env.sim.step_count += 1
        elif self.calls < self.warmup:
            caller = torch.cuda.current_stream(env.device)
            self._stream.wait_stream(caller)
            with torch.cuda.stream(self._stream):
                self._body()
            caller.wait_stream(self._stream)
        else:
            try:
                self._capture()
            except Exception as e:  # a capture that failed executed nothing: rebind the state and run eagerly
                self.failed = f"{type(e).__name__}: {e}"
                self.graph = None
                log.error("graph step: capturing the control step failed, running it eagerly from now on: %s",
                          self.failed.splitlines()[0])
                torch.cuda.synchronize(env.device)
                self._rebind()
                self._body()
            else:
                self.graph.replay()
                env.sim.step_count += 1
        self.calls += 1
        out = _clone_tree(self.out)  # the caller's own tensors (a few copies, no sync)
        env._obs = out[0]
        return out
