# SPDX-License-Identifier: MIT
"""The ``device`` fixture of the kernel tests: every kernel test runs on the CPU, and again on
``cuda:0`` where one exists (marked ``gpu``, skipped without a CUDA device)."""

from __future__ import annotations

import pytest
import warp as wp

wp.config.quiet = True
CUDA = wp.is_cuda_available()
DEVICES = ["cpu", pytest.param("cuda:0", marks=[pytest.mark.gpu, pytest.mark.skipif(not CUDA, reason="needs a CUDA device")])]


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    return request.param
