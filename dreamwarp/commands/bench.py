# SPDX-License-Identifier: MIT
"""``dreamwarp bench <what>``: benchmarks (sim, pd-replay, render, ...), each from a ``_bench_<name>`` module."""

from __future__ import annotations

import argparse
import importlib
import pkgutil

import dreamwarp.commands as commands


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: figures for BENCHMARKS.md")
    bench_sub = p.add_subparsers(dest="bench", required=True, metavar="<what>")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_bench_"):
            importlib.import_module(f"{commands.__name__}.{info.name}").register_bench(bench_sub)
