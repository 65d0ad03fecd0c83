# SPDX-License-Identifier: MIT
"""Entry point for student runs: ``python train/student.py --teacher T --out RUN [train-student options]``.

Same options as ``dreamwarp train-student``. Several GPUs of one host::

    torchrun --standalone --nproc-per-node 4 train/student.py --teacher runs/t --preset gpu-1k --device cuda --out runs/s

Each rank runs its own simulator (``--num-envs`` envs, per rank) on ``cuda:$LOCAL_RANK`` over its own share of each
teacher's clips, with its own seed; the policy's and the online world model's gradients and normaliser statistics
are averaged over ranks (:mod:`dreamwarp.distributed`), so every rank keeps the same student and world model. Rank 0
writes config.json, the reference/ folder (``--reference retarget``), metrics and checkpoints; an error on one rank
stops every rank with that error. Several nodes: ``train/slurm/``.
"""

from __future__ import annotations

import sys

from dreamwarp.cli import main

if __name__ == "__main__":
    code = main(["train-student", *sys.argv[1:]])
    from dreamwarp.distributed import cleanup

    cleanup()
    sys.exit(code)
