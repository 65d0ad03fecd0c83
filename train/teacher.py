# SPDX-License-Identifier: MIT
"""Entry point for teacher training runs: ``python train/teacher.py --out RUN [train-teacher options]``.

Same options as ``dreamwarp train-teacher``. Several GPUs of one host::

    torchrun --standalone --nproc-per-node 4 train/teacher.py --preset gpu --device cuda --out runs/t

Each rank runs its own simulator on ``cuda:$LOCAL_RANK`` with its own seed; gradients and
observation statistics are averaged over ranks (:mod:`dreamwarp.distributed`); rank 0 writes
checkpoints and TensorBoard events. ``--num-envs`` is per rank.
"""

from __future__ import annotations

import sys

from dreamwarp.cli import main

if __name__ == "__main__":
    code = main(["train-teacher", *sys.argv[1:]])
    from dreamwarp.distributed import cleanup

    cleanup()
    sys.exit(code)
