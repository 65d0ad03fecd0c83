# SPDX-License-Identifier: MIT
"""``dreamwarp data check [PATH]`` validates clip files; ``dreamwarp data synth --out DIR`` writes the embedded default clips."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from dreamwarp.commands._args import check_out_dir, emit
from dreamwarp.data.clip import ClipError, HoiClip, clip_from_raw, load_clip
from dreamwarp.data.dataset import load_clips
from dreamwarp.data.synth import default_clips, write_default_clips
from dreamwarp.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("data", help="validate clip files (check) or write the embedded default clips (synth)",
                       description="Clip data: `check` validates a .pt file or a folder of them, `synth` writes the "
                       "embedded procedural default clips (used by every command when no data path is given).")
    verbs = p.add_subparsers(dest="data_verb", required=True, metavar="<check|synth>")
    c = verbs.add_parser("check", help="validate clips; per-object clip counts, frames and duration",
                         description="Validate a .pt clip or every *.pt in a folder (recursively) and print, per object, "
                         "the number of clips, frames, duration and subjects. Without PATH: the embedded default clips. "
                         "Exit status 1 when any file is invalid. By default a bad file fails the load (as it would for "
                         "any other command) and only the invalid files are listed; --skip-invalid also reports the valid ones.")
    c.add_argument("path", nargs="?", default=None, help="a .pt clip or a folder of them (default: the embedded clips)")
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    c.add_argument("--skip-invalid", action="store_true", help="leave invalid files out and report the valid ones too")
    c.add_argument("--seed", type=int, default=0, help="seed of the embedded clips (only without PATH; default 0)")
    c.set_defaults(func=run_check)
    s = verbs.add_parser("synth", help="write the embedded default clips as .pt files",
                         description="Write the procedural default clips (push and carry a box, drag a chair) as "
                         "<DIR>/sub0_<object>_<NNN>.pt, deterministic from the seed.")
    s.add_argument("--out", required=True, metavar="DIR", help="folder to write into (created if needed)")
    s.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    s.set_defaults(func=run_synth)


def _stats(clips: list[HoiClip]) -> dict:
    frames = [c.num_frames for c in clips]
    return {
        "clips": len(clips),
        "frames": sum(frames),
        "min_frames": min(frames),
        "max_frames": max(frames),
        "duration_s": round(sum(c.duration for c in clips), 3),
        "subjects": sorted({c.subject for c in clips}),
    }


def _file_problems(path: Path) -> list[tuple[str, str]]:
    """Every unreadable or invalid file at or under ``path`` (used when nothing in it loads)."""
    if not path.exists():
        return []
    problems = []
    for f in sorted(path.rglob("*.pt")) if path.is_dir() else [path]:
        try:
            load_clip(f)
        except ClipError as e:
            problems.append((str(f), str(e)))
    return problems


def check(path: str | None, seed: int = 0) -> dict:
    """Validation report of a file, folder or (``path=None``) the embedded clips; see :func:`run_check`."""
    invalid: list[tuple[str, str]] = []
    repaired: list[str] = []
    if path is None:
        source = f"embedded default clips (seed {seed})"
        clips = []
        for c in default_clips(seed):
            try:  # the generated clips go through the same validation as files
                clips.append(clip_from_raw(c.to_tensor(), c.name))
            except ClipError as e:
                invalid.append((c.name, str(e)))
    else:
        source = str(path)
        quiet = logging.getLogger("dreamwarp.data.dataset")
        level = quiet.level
        quiet.setLevel(logging.ERROR)  # the skipped files are listed in the report instead
        try:
            cs = load_clips(path, skip_invalid=True)
            clips, invalid, repaired = cs.clips, list(cs.skipped), cs.repair_lines()
        except ClipError as e:  # nothing valid: missing path, empty folder, every file bad
            clips, invalid = [], _file_problems(Path(path)) or [(str(path), str(e))]
        finally:
            quiet.setLevel(level)
    groups: dict[str, list[HoiClip]] = {}
    for c in clips:
        groups.setdefault(c.object_name, []).append(c)
    return {
        "source": source,
        "valid": not invalid,
        "objects": {k: _stats(v) for k, v in sorted(groups.items())},
        "total": _stats(clips) if clips else {"clips": 0, "frames": 0, "duration_s": 0.0, "subjects": []},
        "invalid": [{"path": p, "problem": r} for p, r in invalid],
        "repaired": repaired,  # one line per distinct repair (dreamwarp.data.clip_repair)
    }


def _table(report: dict) -> str:
    rows = [("object", "clips", "frames", "frames/clip", "duration s", "subjects")]
    for name, s in list(report["objects"].items()) + [("total", report["total"])]:
        span = f"{s['min_frames']}-{s['max_frames']}" if s.get("clips") else "-"
        rows.append((name, str(s["clips"]), str(s["frames"]), span, f"{s['duration_s']:.1f}", ", ".join(s["subjects"])))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join([r[0].ljust(widths[0])] + [r[i].rjust(widths[i]) for i in range(1, 5)] + [r[5]]).rstrip() for r in rows]
    rule = "-" * max(len(x) for x in lines)
    return "\n".join([lines[0], rule, *lines[1:-1], rule, lines[-1]])


def run_check(args: argparse.Namespace) -> int:
    if args.path is not None and args.seed != 0:
        raise UserError("dreamwarp data check: --seed applies to the embedded clips only (no PATH)")
    report = check(args.path, args.seed)
    if args.json:
        emit(json.dumps(report, indent=2))
        return 0 if report["valid"] else 1
    emit(f"source: {report['source']}")
    for line in report["repaired"]:
        emit(line)
    if report["valid"] or args.skip_invalid:
        if report["objects"]:
            emit(_table(report))
        else:
            emit("no valid clip")
    if not report["valid"]:
        emit(f"INVALID: {len(report['invalid'])} file(s)")
        for item in report["invalid"]:
            emit(f"  {item['problem']}" if item["problem"].startswith(item["path"]) else f"  {item['path']}: {item['problem']}")
        if not args.skip_invalid:
            n = report["total"]["clips"]
            emit(f"loading fails on these; --skip-invalid would load the {n} valid clip(s) and list them")
    return 0 if report["valid"] else 1


def run_synth(args: argparse.Namespace) -> int:
    out = check_out_dir(args.out)
    paths = write_default_clips(out, args.seed)
    written = {p.resolve() for p in paths}
    others = [f for f in out.rglob("*.pt") if f.resolve() not in written]
    for p in paths:
        emit(p)
    report = check(str(out)) if not others else None
    frames = sum(c.num_frames for c in default_clips(args.seed))
    emit(f"wrote {len(paths)} clips ({frames} frames, seed {args.seed}) to {out}")
    if others:
        emit(f"note: {out} also holds {len(others)} other .pt file(s), which loading the folder reads too")
    elif report is not None and not report["valid"]:
        print("error: the written clips do not validate:", report["invalid"], file=sys.stderr)
        return 1
    return 0
