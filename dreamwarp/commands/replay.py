# SPDX-License-Identifier: MIT
"""``dreamwarp replay [PATH]``: kinematic replay of clips in Rerun (a .rrd file or a live viewer)."""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

from dreamwarp.assets.objects import (
    AssetError,
    ObjectAsset,
    get_object,
    resolve_assets_dir,
)
from dreamwarp.assets.robots import DEFAULT_ROBOT, ROBOT_NAMES
from dreamwarp.commands._args import emit, positive_int
from dreamwarp.commands._rerun_output import add_output_args, output_file, rerun_output
from dreamwarp.data.dataset import load_clips
from dreamwarp.errors import UserError
from dreamwarp.viz.replay import (
    LAYOUTS,
    ReplayConfig,
    replay_blueprint,
    replay_clips,
    select_clips,
)

log = logging.getLogger(__name__)
DEFAULT_OUT = "replay.rrd"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="kinematic replay of clips in Rerun (.rrd file or live viewer)",
                       description="Kinematic replay of HOI clips in Rerun: the humanoid's bodies as their shapes, "
                       "the object mesh (or proxy), contact labels as colours (1 green, 0 grey, -1 red), "
                       "on a 30 fps frame/time timeline. --robot g1|g1-nohands: each clip retargeted to the G1 by IK "
                       "(cached on disk), the robot's collision shapes posed by FK, the object placed as the G1's "
                       "keypoint reference places it, the IK targets and the solution's key bodies as points. "
                       "Open the file with `rerun FILE.rrd`.")
    p.add_argument("path", nargs="?", default=None, help="a .pt clip or a folder of them (default: the embedded clips)")
    add_output_args(p, DEFAULT_OUT)
    p.add_argument("--clip", action="append", default=None, metavar="NAME", help="replay only this clip (repeatable)")
    p.add_argument("--max-clips", type=positive_int, default=None, metavar="K", help="at most K clips")
    p.add_argument("--assets", default=None, metavar="DIR", help="object assets folder (holding objects/<name>/)")
    p.add_argument("--layout", choices=LAYOUTS, default="sequence",
                   help="sequence: clips one after another on the timeline; grid: all at once, side by side")
    p.add_argument("--fk", action="store_true", help="overlay FK of the fitted humanoid from converted joint coordinates "
                   "(SMPL-X only)")
    p.add_argument("--robot", choices=ROBOT_NAMES, default=DEFAULT_ROBOT,
                   help="smplx: the clips' own humanoid; a G1 (the -ik names mean the same here): each clip retargeted "
                   "to it by IK (cached in $DREAMWARP_CACHE/motion_ik), its bodies by FK, the IK targets (orange) and "
                   "key bodies (blue) as points")
    p.add_argument("--show-source", action="store_true",
                   help="with a G1 --robot: also the clip's SMPL-X bodies its key bodies follow (magenta points)")
    p.add_argument("--skip-invalid", action="store_true", help="leave out unreadable clip files instead of failing")
    p.set_defaults(func=run)


def load_objects(names: list[str], assets: str | None, near: str | None) -> dict[str, ObjectAsset | None]:
    """Assets of the named objects; one that cannot be built is logged and drawn as axes."""
    root = resolve_assets_dir(assets, near=near)
    out: dict[str, ObjectAsset | None] = {}
    for n in names:
        try:
            out[n] = get_object(n, root)
        except AssetError as e:
            log.warning("object %s drawn as axes only: %s", n, e)
            out[n] = None
    return out


def check_flags(args: argparse.Namespace) -> None:
    """UserError for flag combinations that mean nothing: --fk with a robot, --show-source without one."""
    if args.robot != "smplx" and args.fk:
        raise UserError(f"--fk overlays the fitted SMPL-X humanoid; with --robot {args.robot} the robot is already "
                        "posed by FK of its retargeted joint angles: drop --fk")
    if args.robot == "smplx" and args.show_source:
        raise UserError("--show-source draws the SMPL-X bodies a robot's key bodies follow: it needs --robot g1 or g1-nohands")


def _replay_robot(rec, args: argparse.Namespace, clips: list, objects: dict):
    """Retarget ``clips`` to ``args.robot`` (cached IK) and log them; returns (summary, IK seconds)."""
    from dreamwarp.assets.motion_ik_cache import retargeted_motions
    from dreamwarp.assets.robots import get_robot
    from dreamwarp.viz.robot_replay import RobotReplayConfig, replay_robot_clips

    spec = get_robot(args.robot, resolve_assets_dir(args.assets, near=args.path))
    t0 = time.perf_counter()
    motions = retargeted_motions(spec, [c.to("cpu") for c in clips])
    t_ik = time.perf_counter() - t0
    summary = replay_robot_clips(rec, spec, clips, motions, objects,
                                 RobotReplayConfig(layout=args.layout, source=args.show_source))
    return summary, t_ik


def run(args: argparse.Namespace) -> int:
    check_flags(args)
    out = output_file(args, DEFAULT_OUT)
    clipset = load_clips(args.path, skip_invalid=args.skip_invalid)
    clips = select_clips(clipset.clips, args.clip, args.max_clips)
    objects = load_objects(sorted({c.object_name for c in clips}), args.assets, args.path)
    t_ik = None
    with rerun_output(args, out, "dreamwarp_replay", blueprint=replay_blueprint(clips[0].fps)) as rec:
        t0 = time.perf_counter()
        if args.robot == "smplx":
            summary = replay_clips(rec, clips, objects, ReplayConfig(layout=args.layout, fk=args.fk))
        else:
            summary, t_ik = _replay_robot(rec, args, clips, objects)
        rec.flush()
        dt = time.perf_counter() - t0
    msg = f"replayed {len(summary.clips)} clip(s), {summary.clip_frames} frames ({summary.total_frames} on the timeline) in {dt:.2f} s"
    if t_ik is not None:
        msg += f" (IK or its cache {t_ik:.2f} s, logging {dt - t_ik:.2f} s; robot {args.robot})"
    if out is not None:
        size = os.path.getsize(out)
        msg += f"; wrote {Path(out)} ({size / 1e6:.2f} MB, {size / max(summary.clip_frames, 1) / 1e3:.1f} kB/frame)"
    emit(msg)
    return 0
