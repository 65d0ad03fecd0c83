# SPDX-License-Identifier: MIT
"""Checks of command-line values made before any simulator is built.

``argparse`` types (``device``, ``positive_int``, ...) turn a bad number or device into one usage
error line; the ``check_*`` functions raise :class:`~dreamwarp.errors.UserError` for output paths
that cannot be written, and :func:`atomic_output` writes a file under a temporary name and renames
it, so nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from dreamwarp.errors import UserError

# -------------------------------------------------------------------------- the document stream
_document: TextIO | None = None


def set_document_stream(stream: TextIO | None) -> None:
    """Where :func:`emit` writes (the CLI sets the process's real stdout while library output goes to stderr)."""
    global _document
    _document = stream


def emit(*parts: object, sep: str = " ", end: str = "\n") -> None:
    """Print a command's result (its table or JSON document) to stdout; everything else goes to stderr."""
    stream = _document if _document is not None else sys.stdout
    print(*parts, sep=sep, end=end, file=stream)
    stream.flush()


# -------------------------------------------------------------------------- argparse types
def device(text: str) -> str:
    """``cpu``, ``cuda``, ``cuda:K``: a device this machine has (checked through torch)."""
    import torch

    try:
        d = torch.device(text)
    except (RuntimeError, ValueError) as e:
        raise argparse.ArgumentTypeError(f"{text!r} is not a device: expected cpu, cuda or cuda:K") from e
    if d.type == "cpu":
        return text
    if d.type != "cuda":
        raise argparse.ArgumentTypeError(f"{text!r}: dreamwarp runs on cpu or cuda devices, not {d.type}")
    if not torch.cuda.is_available():
        raise argparse.ArgumentTypeError(f"{text!r}: this machine has no CUDA device (torch sees none); use --device cpu")
    count = torch.cuda.device_count()
    if d.index is not None and d.index >= count:
        raise argparse.ArgumentTypeError(f"{text!r}: this machine has {count} CUDA device(s), cuda:0 to cuda:{count - 1}")
    return text


def _number(text: str, kind: type, low: float, what: str) -> int | float:
    try:
        v = kind(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from e
    if kind is float and not (v == v and abs(v) != float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    if v < low or (what == "positive" and v == 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a {what} {'integer' if kind is int else 'number'}")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1 (iterations, env counts, repeats, steps)."""
    return int(_number(text, int, 1, "positive"))


def nonneg_int(text: str) -> int:
    """An integer >= 0."""
    return int(_number(text, int, 0, "non-negative"))


def positive_float(text: str) -> float:
    """A finite number > 0 (mass scales, time limits, learning rates)."""
    return float(_number(text, float, 0.0, "positive"))


def nonneg_float(text: str) -> float:
    """A finite number >= 0 (noise levels)."""
    return float(_number(text, float, 0.0, "non-negative"))


# -------------------------------------------------------------------------- output paths
def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists():
        p = p.parent
    return p


def _check_writable_parent(path: Path, what: str) -> None:
    """The nearest existing folder of ``path`` (itself when it is an existing folder) must take a new file: checked
    by creating (and removing) a probe file there, since ``os.access`` is always true for root and knows nothing
    of read-only or virtual file systems (``/proc``). The error names the user's ``path`` and option ``what``."""
    base = path if path.is_dir() else _nearest_existing(path.parent)
    if not base.is_dir():
        raise UserError(f"{what} {path}: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".dreamwarp-probe-", dir=base)
    except OSError as e:
        raise UserError(f"{what} {path}: {base} is not writable ({e.strerror or type(e).__name__})") from e
    os.close(fd)
    os.unlink(probe)


def check_out_dir(path: str | Path, what: str = "--out") -> Path:
    """A folder that is or can be created and written: error if it is a file or not writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{what} {p}: exists and is a file, not a folder")
    _check_writable_parent(p, what)
    return p


def check_out_file(path: str | Path, suffixes: tuple[str, ...] = (), what: str = "--out") -> Path:
    """A file that can be written: error if it is a folder, has the wrong suffix or its folder is not writable."""
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{what} {p}: is a folder; expected a file name{' ending in ' + ' or '.join(suffixes) if suffixes else ''}")
    if suffixes and p.suffix not in suffixes:
        raise UserError(f"{what} {p}: expected a file name ending in {' or '.join(suffixes)}")
    _check_writable_parent(p, what)
    return p


def check_in_path(path: str | Path, what: str, *, kind: str = "any") -> Path:
    """An input that exists (``kind`` "file", "dir" or "any")."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{what} {p}: no such {'file' if kind == 'file' else 'folder' if kind == 'dir' else 'file or folder'}")
    if kind == "file" and not p.is_file():
        raise UserError(f"{what} {p}: is a folder, expected a file")
    if kind == "dir" and not p.is_dir():
        raise UserError(f"{what} {p}: is a file, expected a folder")
    return p


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``, on error removed."""
    p = Path(path)
    tmp = p.with_name(f".{p.stem}.partial{p.suffix}")
    try:
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            yield tmp
            os.replace(tmp, p)
        except OSError as e:  # one line naming the user's path, not the temporary name
            if e.filename is None or str(e.filename) not in (str(tmp), *map(str, (p, *p.parents))):
                raise
            raise UserError(f"{p}: cannot write it ({e.strerror or type(e).__name__})") from e
    finally:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        elif tmp.exists():
            tmp.unlink()


# -------------------------------------------------------------------------- data and asset paths
def absolute(path: str | Path | None) -> str | None:
    """An absolute path string (run configs store these, so a run folder works from any directory)."""
    return None if path is None else str(Path(path).expanduser().absolute())


def assets_near(assets: str | None, data: str | None) -> str | None:
    """``--assets``, else $DREAMWARP_ASSETS, else an ``assets`` folder found next to (or above) the data; absolute."""
    from dreamwarp.assets.objects import resolve_assets_dir

    if assets is not None:
        check_in_path(assets, "--assets", kind="dir")
    return absolute(resolve_assets_dir(assets, near=data))
