# SPDX-License-Identifier: MIT
"""Optional ``torch.compile`` of the task's pure tensor terms (observations, reward, terminations).

The task terms are a few thousand small element-wise torch ops per step. On a GPU they are bound
by kernel launches, not arithmetic; compiled, they fuse into a few dozen kernels. On a 2-core CPU
the teacher observation went from 9.1 ms to 1.1 ms per call for 16 envs, after a 112 s compile.

:func:`maybe_compile` returns the function itself when compilation is off. When on, the first call
compiles; if compilation fails (no C++ compiler or Triton on the machine, an unsupported op after a
torch upgrade) the error is logged once and the function runs eagerly from then on: a run never
stops because of the optimisation, and its numbers are the same either way.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Any, TypeVar

import torch

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])


class _CompiledOrEager:
    """Calls the compiled function; falls back to the eager one (logged) if compilation fails."""

    def __init__(self, fn: Callable[..., Any], backend: str, fullgraph: bool) -> None:
        self.fn = fn
        self.name = getattr(fn, "__qualname__", repr(fn))
        self.compiled: Callable[..., Any] | None = torch.compile(fn, backend=backend, dynamic=False, fullgraph=fullgraph)
        self.failed: str | None = None
        functools.update_wrapper(self, fn)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self.compiled is None:
            return self.fn(*args, **kwargs)
        try:
            return self.compiled(*args, **kwargs)
        except Exception as e:  # compiler failures surface here (BackendCompilerFailed, Unsupported, ...)
            if not _is_compiler_error(e):
                raise
            self.failed = f"{type(e).__name__}: {e}"
            log.error("torch.compile of %s failed, running it eagerly from now on: %s", self.name, self.failed.splitlines()[0])
            self.compiled = None
            return self.fn(*args, **kwargs)


def _is_compiler_error(e: Exception) -> bool:
    mod = type(e).__module__ or ""
    return mod.startswith(("torch._dynamo", "torch._inductor", "triton")) or type(e).__name__ in ("BackendCompilerFailed", "InductorError")


def maybe_compile(fn: F, enabled: bool, *, backend: str = "inductor", fullgraph: bool = False) -> F:
    """``fn`` compiled with torch.compile (static shapes) when ``enabled``, else ``fn`` itself."""
    if not enabled:
        return fn
    return _CompiledOrEager(fn, backend, fullgraph)  # type: ignore[return-value]
