# SPDX-License-Identifier: MIT
"""Where ``dreamwarp replay`` and ``dreamwarp view`` send their Rerun recording: one choice, one place.

A .rrd file (``--out FILE``, written under a temporary name and renamed when complete; the command's default
file when no viewer option is given), a native viewer (``--spawn``), a running viewer (``--connect [URL]``) or
a web viewer served until Ctrl-C (``--serve``). Viewers are checked before the command's work starts, so a
missing display costs no simulation.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Iterator
from typing import Any

from dreamwarp.commands._args import atomic_output, check_out_file, emit
from dreamwarp.errors import UserError
from dreamwarp.viz.rerun_log import (
    DEFAULT_GRPC_URL,
    ViewerUnavailable,
    close_recording,
    open_recording,
)


def add_output_args(p: argparse.ArgumentParser, default_out: str) -> None:
    """``--out`` and the viewer options (``--spawn`` | ``--connect [URL]`` | ``--serve``, one at most)."""
    p.add_argument("--out", default=None, help=f"write a .rrd file (default {default_out} when no viewer option is given)")
    live = p.add_mutually_exclusive_group()
    live.add_argument("--spawn", action="store_true", help="start a native Rerun viewer and stream to it")
    live.add_argument("--connect", nargs="?", const=DEFAULT_GRPC_URL, default=None, metavar="URL",
                      help=f"stream to a running viewer (default {DEFAULT_GRPC_URL})")
    live.add_argument("--serve", action="store_true", help="serve a web viewer (gRPC :9876, web :9090) until Ctrl-C")


def output_file(args: argparse.Namespace, default_out: str) -> str | None:
    """The .rrd file to write (checked): ``--out``, else ``default_out`` when no viewer option is given, else None."""
    out = args.out
    if out is None and not (args.spawn or args.connect is not None or args.serve):
        out = default_out
    if out is not None:
        check_out_file(out, (".rrd",))
    return out


@contextlib.contextmanager
def rerun_output(args: argparse.Namespace, out: str | None, application_id: str, *,
                 blueprint: Any = None) -> Iterator[Any]:
    """The recording (a ``rerun.RecordingStream``) to every sink the options name; ``out`` from :func:`output_file`.
    On a clean exit the recording is flushed, served until Ctrl-C with ``--serve``, and closed, and the .rrd file
    gets its name; an error inside leaves no file behind. A viewer that cannot be used here is a UserError."""
    verb = application_id.removeprefix("dreamwarp_")
    with contextlib.ExitStack() as stack:
        target = stack.enter_context(atomic_output(out)) if out is not None else None  # renamed to out when complete
        try:
            rec = open_recording(application_id, out=None if target is None else str(target), spawn=args.spawn,
                                 connect=args.connect, serve=args.serve, blueprint=blueprint)
        except ViewerUnavailable as e:
            raise UserError(f"dreamwarp {verb}: {e}") from e
        yield rec
        rec.flush()
        if args.serve:
            serve_until_interrupted()
        close_recording(rec)


def serve_until_interrupted() -> None:
    """Serve the web viewer for the recording's gRPC server until Ctrl-C."""
    from rerun import serve_web_viewer

    serve_web_viewer(open_browser=False, connect_to=DEFAULT_GRPC_URL)
    emit(f"serving: open http://localhost:9090/?url={DEFAULT_GRPC_URL} (or `rerun --connect {DEFAULT_GRPC_URL}`); Ctrl-C stops")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
