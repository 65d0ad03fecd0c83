# SPDX-License-Identifier: MIT
"""Shared simulator fixture (one Newton build + MuJoCo-Warp JIT per session) and a host-sync detector."""

from __future__ import annotations

import contextlib

import pytest
import torch
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # Warp 1.20: quiet is gone; silences module-load lines


class HostSyncError(AssertionError):
    """Code under a no-host-sync guard read device data on the host."""


@contextlib.contextmanager
def forbid_host_sync():
    """Fail on anything that would make the host wait for the device on a GPU.

    On the CPU nothing really waits, so the guard makes those calls raise instead: torch's
    ``.item/.tolist/.cpu/.numpy``, truthiness/``int``/``float`` of a tensor, ``nonzero``, boolean-mask
    indexing, ``torch.tensor(list)`` (a host-to-device copy on a GPU), and Warp's ``array.numpy/list``,
    ``wp.synchronize*`` and host copies.
    """
    patches: list[tuple[object, str, object]] = []

    def ban(owner, name):
        orig = getattr(owner, name)

        def banned(*args, **kwargs):
            raise HostSyncError(f"host sync: {getattr(owner, '__name__', owner)}.{name} called")

        patches.append((owner, name, orig))
        setattr(owner, name, banned)

    for name in ("item", "tolist", "cpu", "numpy", "__bool__", "__int__", "__float__", "__index__", "nonzero"):
        ban(torch.Tensor, name)
    for name in ("nonzero", "masked_select", "tensor", "unique"):
        ban(torch, name)
    for name in ("numpy", "list"):
        ban(wp.array, name)
    for name in ("synchronize", "synchronize_device", "synchronize_stream"):
        ban(wp, name)

    orig_getitem, orig_setitem = torch.Tensor.__getitem__, torch.Tensor.__setitem__

    def _has_bool_index(idx) -> bool:
        items = idx if isinstance(idx, tuple) else (idx,)
        return any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in items)

    def getitem(self, idx):
        if _has_bool_index(idx):
            raise HostSyncError("host sync: boolean-mask indexing")
        return orig_getitem(self, idx)

    def setitem(self, idx, value):
        if _has_bool_index(idx):
            raise HostSyncError("host sync: boolean-mask assignment")
        return orig_setitem(self, idx, value)

    patches += [(torch.Tensor, "__getitem__", orig_getitem), (torch.Tensor, "__setitem__", orig_setitem)]
    torch.Tensor.__getitem__, torch.Tensor.__setitem__ = getitem, setitem
    try:
        yield
    finally:
        for owner, name, orig in reversed(patches):
            setattr(owner, name, orig)


@pytest.fixture(scope="session")
def chair_sim():
    """3 worlds of humanoid + procedural chair on the CPU, MuJoCo-Warp (the default solver)."""
    from dreamwarp.assets.objects import get_object
    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.simulator import Simulator

    return Simulator(SimConfig(device="cpu", num_worlds=3), get_object("chair"))


@pytest.fixture
def no_host_sync():
    """The :func:`forbid_host_sync` context manager (``no_host_sync.error`` is its exception)."""
    forbid_host_sync.error = HostSyncError
    return forbid_host_sync
