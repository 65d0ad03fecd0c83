# SPDX-License-Identifier: MIT
"""Entry point for teacher training runs: ``python train/teacher.py --out RUN [train-teacher options]``.

Same options as ``dreamwarp train-teacher``. Under ``torchrun`` each rank would run its own
simulator on ``cuda:$LOCAL_RANK``; gradient all-reduce across ranks is not implemented yet, so a
multi-process launch is refused instead of silently training independent copies.
"""

from __future__ import annotations

import os
import sys

from dreamwarp.cli import main

if __name__ == "__main__":
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        sys.exit("train/teacher.py: multi-process (torchrun) training is not implemented yet; run one process per GPU")
    sys.exit(main(["train-teacher", *sys.argv[1:]]))
