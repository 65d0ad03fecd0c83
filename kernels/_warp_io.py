# SPDX-License-Identifier: MIT
"""Zero-copy torch -> Warp views for kernel inputs, with shape/dtype/device checks (metadata only,
no host synchronisation)."""

from __future__ import annotations

import contextlib
from typing import Any

import torch
import warp as wp

_WIDTH = {wp.vec3: 3, wp.quat: 4, wp.transform: 7, wp.float32: 1, wp.int32: 1}
_TORCH_DTYPE = {wp.vec3: torch.float32, wp.quat: torch.float32, wp.transform: torch.float32,
                wp.float32: torch.float32, wp.int32: torch.int32}


def warp_device_of(device: str | torch.device) -> wp.context.Device:
    """The Warp device for a torch-style device string ("cpu", "cuda", "cuda:1")."""
    return wp.get_device(str(device))


def as_wp(x: Any, dtype: Any, shape: tuple[int, ...], name: str, device: str) -> wp.array:
    """View ``x`` as a Warp array of ``dtype`` with outer ``shape`` (e.g. vec3 [N, B] from [N, B, 3]).

    ``x`` is a torch tensor (float32/int32 on ``device``; strided views such as
    ``body_q[:, :52, :3]`` are fine as long as each vector's components are adjacent) or a Warp
    array of that dtype and shape. Raises ValueError/TypeError naming the argument otherwise.
    """
    if isinstance(x, wp.array):
        if x.dtype != dtype or tuple(x.shape) != tuple(shape):
            raise ValueError(f"{name}: expected Warp array {dtype.__name__}{list(shape)}, got {x.dtype.__name__}{list(x.shape)}")
        if str(x.device) != str(warp_device_of(device)):
            raise ValueError(f"{name}: on {x.device}, expected {device}")
        return x
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch tensor or Warp array, got {type(x).__name__}")
    width = _WIDTH[dtype]
    want = tuple(shape) + ((width,) if width > 1 else ())
    if tuple(x.shape) != want:
        raise ValueError(f"{name}: expected shape {list(want)}, got {list(x.shape)}")
    if x.dtype != _TORCH_DTYPE[dtype]:
        raise TypeError(f"{name}: expected {_TORCH_DTYPE[dtype]}, got {x.dtype}")
    if x.device != torch.device(device) and not (x.device.type == "cuda" and torch.device(device).type == "cuda"
                                                    and torch.device(device).index in (None, x.device.index)):
        raise ValueError(f"{name}: on {x.device}, expected {device}")
    if width > 1 and x.stride(-1) != 1:
        raise ValueError(f"{name}: the {width} components of each element must be adjacent (strides {x.stride()})")
    return wp.from_torch(x, dtype=dtype)


_STREAMS: dict[int, wp.Stream] = {}


def torch_stream(device: str | wp.context.Device):
    """Context in which Warp launches go to torch's current CUDA stream of ``device`` (on the CPU:
    nothing), so kernels are ordered after the torch work that wrote their inputs and before the
    torch work that reads their outputs, without host synchronisation."""
    wdev = wp.get_device(str(device))
    if not wdev.is_cuda:
        return contextlib.nullcontext()
    ts = torch.cuda.current_stream(torch.device(f"cuda:{wdev.ordinal}"))
    s = _STREAMS.get(ts.cuda_stream)
    if s is None:
        s = _STREAMS[ts.cuda_stream] = wp.stream_from_torch(ts)
    return wp.ScopedStream(s)
