# SPDX-License-Identifier: MIT
"""Entry point for offline world-model runs: ``python train/world_model.py --rollouts R --out RUN [train-wm options]``.

Same options as ``dreamwarp train-wm``. Several GPUs of one host::

    torchrun --standalone --nproc-per-node 4 train/world_model.py --rollouts roll --preset gpu --device cuda --out runs/wm

Each rank trains on its own contiguous share of the recorded envs on ``cuda:$LOCAL_RANK`` with its own replay
sampling; gradients and the head-target statistics are averaged over ranks (:mod:`dreamwarp.distributed`), so the
ranks keep one model; the replay batch is per rank. Rank 0 writes config.json, run.json, metrics and checkpoint.pt;
an error on one rank stops every rank with that error. A resume needs the same number of processes. Several nodes:
``train/slurm/``.
"""

from __future__ import annotations

import sys

from dreamwarp.cli import main

if __name__ == "__main__":
    code = main(["train-wm", *sys.argv[1:]])
    from dreamwarp.distributed import cleanup

    cleanup()
    sys.exit(code)
