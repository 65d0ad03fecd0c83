# SPDX-License-Identifier: MIT
"""The ``dreamwarp`` command line: ``dreamwarp <verb> ...``.

Each verb lives in its own module under :mod:`dreamwarp.commands` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (returning an exit status).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import pkgutil
import sys
from collections.abc import Iterator
from typing import NoReturn

import dreamwarp.commands as commands
from dreamwarp.commands._args import set_document_stream


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors: ``error: dreamwarp <verb>: <what>`` and exit status 2."""

    def error(self, message: str) -> NoReturn:  # noqa: D102
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dreamwarp", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging, library output and full tracebacks")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="<verb>", parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue  # helpers of a verb (e.g. _bench_sim), not verbs
        try:
            module = importlib.import_module(f"{commands.__name__}.{info.name}")
        except ImportError as e:  # a verb whose dependency is missing here must not break the others
            _register_unavailable(sub, info.name, e)
            continue
        register = getattr(module, "register", None)
        if register is None:
            raise RuntimeError(f"dreamwarp.commands.{info.name} has no register(subparsers)")
        register(sub)
    return parser


def _register_unavailable(sub: argparse._SubParsersAction, module_name: str, error: ImportError) -> None:
    verb = module_name.replace("_", "-")
    p = sub.add_parser(verb, help=f"(unavailable here: {error})", add_help=False)

    def fail(args: argparse.Namespace) -> int:
        print(f"error: 'dreamwarp {verb}' cannot run here: {error}", file=sys.stderr)
        return 2

    p.set_defaults(func=fail, unavailable=True)


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean bad input (shown as one line), as opposed to bugs (shown with a traceback)."""
    from dreamwarp.assets.objects import AssetError
    from dreamwarp.data.clip import ClipError
    from dreamwarp.errors import UserError

    return (UserError, ClipError, AssetError, FileNotFoundError, FileExistsError, NotADirectoryError, IsADirectoryError,
            PermissionError, ValueError)


@contextlib.contextmanager
def _library_output_to_stderr(verbose: bool) -> Iterator[None]:
    """stdout carries only the command's document (tables, JSON): library prints (Python's and native
    code's, e.g. Warp's banner and module-load lines) go to stderr; Warp is quiet unless ``-v``."""
    try:
        import warp as wp

        wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
    except ImportError:  # pragma: no cover - warp is a dependency
        pass
    doc = sys.stdout
    redirect_fd = doc is sys.__stdout__ and doc is not None
    saved_fd = None
    if redirect_fd:  # the real process stdout: native writes to fd 1 go to fd 2 as well
        doc.flush()
        saved_fd = os.dup(1)
        doc = os.fdopen(os.dup(saved_fd), "w", buffering=1)
        os.dup2(2, 1)
    set_document_stream(doc)
    real_stdout, sys.stdout = sys.stdout, sys.stderr
    try:
        yield
    finally:
        sys.stdout = real_stdout
        set_document_stream(None)
        doc.flush()
        if saved_fd is not None:
            sys.stderr.flush()
            os.dup2(saved_fd, 1)
            os.close(saved_fd)
            doc.close()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "unavailable", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    with _library_output_to_stderr(args.verbose):
        try:
            return int(args.func(args) or 0)
        except _user_errors() as e:
            if args.verbose:
                raise
            message = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            print(f"error: {message}" + ("" if "-v" in message else " (-v for details)"), file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":
    sys.exit(main())
