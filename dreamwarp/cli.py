# SPDX-License-Identifier: MIT
"""The ``dreamwarp`` command line: ``dreamwarp <verb> ...``.

Each verb lives in its own module under :mod:`dreamwarp.commands` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (returning an exit status).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys

import dreamwarp.commands as commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dreamwarp", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="<verb>")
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "unavailable", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
