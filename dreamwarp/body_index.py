# SPDX-License-Identifier: MIT
"""Index tensors of body (or frame-offset) ids, made once per device.

Indexing a CUDA tensor with a Python list builds the index on the host and copies it to the device
(a pageable host-to-device copy, which synchronises the stream) on every call. Task terms run every
control step, so they index with these cached device tensors instead.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch


def index_tensor(ids: Sequence[int], device: torch.device | str) -> torch.Tensor:
    """The ids as a long tensor on ``device``, created on first use and then reused.

    Under torch.compile the index becomes a constant of the compiled graph instead."""
    if torch.compiler.is_compiling():
        return torch.tensor([int(i) for i in ids], dtype=torch.long, device=device)
    return _cached(tuple(int(i) for i in ids), str(torch.device(device)))


@functools.lru_cache(maxsize=256)
def _cached(ids: tuple[int, ...], device: str) -> torch.Tensor:
    return torch.tensor(ids, dtype=torch.long, device=device)
