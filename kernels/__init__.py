# SPDX-License-Identifier: MIT
"""Custom Warp kernels (imported as ``dreamwarp.kernels``)."""
