#!/usr/bin/env python
# SPDX-License-Identifier: MIT
"""Screenshot of the Rerun viewer on a recording, rendered headless (how docs/img/rerun_view.png is made).

    python scripts/rerun_screenshot.py dreamwarp-demo/demo.rrd --out docs/img/rerun_view.png [--frame N]

Starts ``rerun --headless`` (the viewer driven offscreen, no window or display needed) on a free port, opens the
recording with its blueprint, collapses the side and time panels, puts the time cursor on ``--frame`` (default:
the middle of the ``frame`` timeline), and saves the viewer's screenshot as a PNG whose longest side is at most
``--max-side`` pixels. The viewer renders through wgpu: it needs a graphics adapter, a GPU's driver or, on a
machine without one, Mesa's software Vulkan driver lavapipe (Debian / Ubuntu: ``apt install mesa-vulkan-drivers``;
OpenGL through llvmpipe is not enough for rerun-sdk 0.41's headless viewer, which then fails with "Failed to get
render context"). On a loaded CPU a software-rendered frame takes seconds; the screenshot is retried.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

PANEL_COMMANDS = ("ui.toggle_blueprint_panel", "ui.toggle_selection_panel", "recording.toggle_time_panel")
TIMELINE = "frame"  # dreamwarp.viz's per-control-step sequence timeline
NO_ADAPTER_HINT = ("the headless viewer needs a graphics adapter: a GPU driver, or Mesa's lavapipe "
                   "(apt install mesa-vulkan-drivers)")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rrd", type=Path, help="the recording (.rrd), e.g. dreamwarp-demo/demo.rrd")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--frame", type=int, default=None, help=f"time on the '{TIMELINE}' timeline (default: its middle)")
    p.add_argument("--size", default="1400x860", help="viewer window in logical points, WxH (default 1400x860)")
    p.add_argument("--max-side", type=int, default=1600, help="longest side of the PNG in pixels (default 1600)")
    p.add_argument("--keep-panels", action="store_true", help="keep the blueprint, selection and time panels open")
    p.add_argument("--renderer", choices=("vulkan", "gl"), default=None,
                   help="the viewer's graphics backend (default: rerun's choice, Vulkan where there is a driver)")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for the viewer and the recording")
    return p.parse_args(argv)


def rerun_executable() -> str:
    """The ``rerun`` CLI next to this Python (the venv's rerun-sdk), else the one on PATH."""
    here = Path(sys.executable).with_name("rerun")
    found = str(here) if here.is_file() else shutil.which("rerun")
    if found is None:
        raise SystemExit("rerun_screenshot: no `rerun` executable (pip install rerun-sdk)")
    return found


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def middle_frame(timelines: list[Any]) -> int:
    """The middle of the recording's ``frame`` timeline (0 if it has none)."""
    for t in timelines:
        if t.name == TIMELINE and t.start is not None and t.end is not None:
            return (int(t.start) + int(t.end)) // 2
    return 0


def _fail(proc: subprocess.Popen, log: Path, what: str) -> None:
    tail = log.read_text(errors="replace").splitlines()[-15:] if log.is_file() else []
    raise SystemExit(f"rerun_screenshot: {what} (viewer exit code {proc.poll()}); {NO_ADAPTER_HINT}\n" + "\n".join(tail))


def connect(proc: subprocess.Popen, port: int, log: Path, timeout: float):
    """A ViewerClient on the spawned viewer, once it answers."""
    from rerun.experimental import ViewerClient

    deadline = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            _fail(proc, log, "the viewer stopped before it answered")
        try:
            client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
            client.get_state()
            return client
        except ConnectionError:  # not listening yet
            if time.monotonic() > deadline:
                _fail(proc, log, f"the viewer did not answer within {timeout:.0f} s")
            time.sleep(1.0)


def load(client: Any, rrd: Path, timeout: float) -> Any:
    """Open the recording and wait until it has arrived; returns its Recording entry."""
    opened = client.open(str(rrd.resolve()))
    deadline = time.monotonic() + timeout
    while True:
        state = client.get_state()
        recs = [r for r in state.recordings if r.store_id in opened.store_ids] or state.recordings
        if not state.loading and recs and all(r.timelines for r in recs):
            return recs[0]
        if time.monotonic() > deadline:
            raise SystemExit(f"rerun_screenshot: {rrd} did not load within {timeout:.0f} s (still: {state.loading})")
        time.sleep(1.0)


def screenshot(client: Any, max_side: int, attempts: int = 6) -> bytes:
    """The viewer's PNG, retried: a software-rendered frame can outlast the viewer's GPU wait on a busy CPU."""
    for attempt in range(attempts):
        try:
            png = client.take_screenshot(max_size=max_side)
            if png:
                return png
        except (TimeoutError, RuntimeError) as e:  # the wait for a software-rendered frame timed out
            print(f"rerun_screenshot: attempt {attempt + 1} failed: {e}", file=sys.stderr)
        time.sleep(2.0)
    raise SystemExit(f"rerun_screenshot: no screenshot after {attempts} attempts")


def stop(proc: subprocess.Popen, wait_s: float = 10.0) -> None:
    """End the viewer with its children (the ``rerun`` script runs the viewer binary as a child): SIGTERM to its
    process group, SIGKILL if the group outlives ``wait_s``."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            proc.poll()  # reap the script, so that only live members keep the group
            os.killpg(proc.pid, 0)  # ProcessLookupError once the group is gone
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if not args.rrd.is_file():
        raise SystemExit(f"rerun_screenshot: {args.rrd}: no such recording")
    w, _, h = args.size.partition("x")
    if not (w.isdigit() and h.isdigit()):
        raise SystemExit(f"rerun_screenshot: --size {args.size!r}: expected WxH, e.g. 1400x860")
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "viewer.log"
        with log.open("w") as f:
            cmd = [rerun_executable(), "--headless", "--port", str(port), "--window-size", args.size, "--hide-welcome-screen"]
            proc = subprocess.Popen(cmd + (["--renderer", args.renderer] if args.renderer else []), stdout=f,
                                    stderr=subprocess.STDOUT, start_new_session=True)
        try:
            client = connect(proc, port, log, args.timeout)
            rec = load(client, args.rrd, args.timeout)
            if not args.keep_panels:
                for command in PANEL_COMMANDS:
                    client.run_command(command)
            frame = middle_frame(rec.timelines) if args.frame is None else args.frame
            client.set_time(TIMELINE, sequence=frame, play_state="paused")
            time.sleep(3.0)  # a few frames for the layout and the images to settle
            png = screenshot(client, args.max_side)
        finally:
            stop(proc)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(png)
    print(f"wrote {args.out} ({len(png) / 1e3:.0f} kB, {args.rrd} at {TIMELINE} {frame})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
