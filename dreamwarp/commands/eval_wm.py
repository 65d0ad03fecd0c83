# SPDX-License-Identifier: MIT
"""``dreamwarp eval-wm``: object-position error (cm) of a trained world model on held-out recorded rollouts.

    dreamwarp eval-wm --checkpoint RUN --rollouts DIR [--envs 0:64] [--burn-in 5] [--device cpu] [--json]
"""

from __future__ import annotations

import argparse
import json
import logging

import torch

from dreamwarp.commands._args import check_in_path, device, emit, nonneg_int
from dreamwarp.errors import UserError
from dreamwarp.learn.world_model.quality import evaluate_world_model
from dreamwarp.learn.rollouts.file import RolloutReader
from dreamwarp.learn.world_model.run import load_world_model
from dreamwarp.models.wm_batch import fields_for

log = logging.getLogger(__name__)


def parse_env_slice(text: str | None, num_envs: int) -> slice:
    """'START:STOP' (either may be empty) -> a slice within [0, num_envs); error on a bad or empty range."""
    if text is None:
        return slice(0, num_envs)
    try:
        lo_s, hi_s = text.split(":")
        lo = int(lo_s) if lo_s else 0
        hi = int(hi_s) if hi_s else num_envs
    except ValueError as e:
        raise UserError(f"--envs {text!r}: expected START:STOP") from e
    if not 0 <= lo < hi <= num_envs:
        raise UserError(f"--envs {text!r}: need 0 <= START < STOP <= {num_envs}")
    return slice(lo, hi)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval-wm", help="world-model head quality (object-position error, cm) on recorded rollouts",
                       description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="train-wm run directory (or its checkpoint.pt)")
    p.add_argument("--rollouts", required=True, help="rollout directory to evaluate on (held out from training)")
    p.add_argument("--envs", default=None, help="env columns START:STOP (default: all)")
    p.add_argument("--burn-in", type=nonneg_int, default=5, help="skip this many steps after every episode start")
    p.add_argument("--device", default="cpu", type=device)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    dev = torch.device(args.device)
    check_in_path(args.checkpoint, "--checkpoint")
    check_in_path(args.rollouts, "--rollouts", kind="dir")
    reader = RolloutReader(args.rollouts)
    try:
        model, ckpt = load_world_model(args.checkpoint, dev)
    except (FileNotFoundError, UserError):
        raise
    except Exception as e:  # a malformed config.json or a truncated checkpoint.pt: name the run, not a traceback
        raise UserError(f"--checkpoint {args.checkpoint}: cannot load the world model ({type(e).__name__}: {str(e).strip()[:160]})") from e
    if fields_for(model.cfg) != reader.spec:
        raise UserError(f"{reader.dir}: rollout fields do not match the model's config")
    envs = parse_env_slice(args.envs, reader.num_envs)
    q = evaluate_world_model(model, reader.load("cpu", envs), burn_in=args.burn_in)
    res = q.to_dict() | {"checkpoint_step": int(ckpt["step"]), "envs": [envs.start, envs.stop]}
    if args.json:
        emit(json.dumps(res, indent=2))
    else:
        emit(f"object position error: mean {q.obj_pos_err_cm_mean:.2f} cm, median {q.obj_pos_err_cm_median:.2f} cm, "
              f"p90 {q.obj_pos_err_cm_p90:.2f} cm over {q.steps} steps "
              f"(constant-prediction baseline {q.baseline_obj_pos_err_cm:.2f} cm)")
        if q.contact_accuracy is not None:
            emit(f"contact accuracy {q.contact_accuracy:.3f}")
        if q.reward_mae is not None:
            emit(f"reward MAE {q.reward_mae:.4f}")
    return 0
