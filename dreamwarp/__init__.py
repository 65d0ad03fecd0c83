# SPDX-License-Identifier: MIT
"""dreamwarp: DreamMimic-style visuomotor humanoid-object interaction tracking on Newton + Warp."""

__version__ = "0.1.0"
