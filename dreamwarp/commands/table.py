# SPDX-License-Identifier: MIT
"""``dreamwarp table RUN... [--out F.md] [--csv F.csv] [--only-given] [--paper]``: the evaluations of any runs in the paper's
layout (Succ / Time / E_r / E_o per dataset and object mass), rows missing or trained with less than the paper's
budget marked (:func:`dreamwarp.eval.paper_table.paper_table`). A run scored against another reference than the
paper scores its kind against (students: the teachers' retarget; teachers: the MoCap) is a row of its own, its run
label marked ``[vs MoCap]`` or ``[vs retarget]`` (docs/reference.md#the-table).

RUN is a run folder (its ``eval_*/summary.json``: ``dreamwarp eval RUN --mass-scale K`` writes them there), an
``eval --out`` folder, a pipeline's run folder (``eval/*.json``) or an evaluation JSON file. The Markdown goes to
stdout unless ``--out`` is given.
"""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("table", help="collect runs' evaluations into the paper's tables (Markdown and CSV), rows "
                                     "missing or under the paper's budget marked")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folder, eval folder or evaluation JSON (repeat)")
    p.add_argument("--out", default=None, help="write the Markdown table here (default: stdout)")
    p.add_argument("--csv", default=None, help="also write the table as CSV here")
    p.add_argument("--only-given", action="store_true",
                   help="only the given runs' rows (default: every paper row, those without a run marked missing)")
    p.add_argument("--paper", action="store_true",
                   help="show the DreamMimic paper's numbers above each paper row, and its dataset columns")
    p.add_argument("--title", default=None, help="a heading above the Markdown table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dreamwarp.commands._args import check_out_file, emit
    from dreamwarp.eval.paper_table import paper_table, write_table

    if args.out is not None:
        check_out_file(args.out, (".md",), "--out")
    if args.csv is not None:
        check_out_file(args.csv, (".csv",), "--csv")
    table = paper_table(args.runs, paper_rows=not args.only_given, with_paper=args.paper)
    written = write_table(table, args.out, args.csv, title=args.title)
    if args.out is None:
        emit(table.to_markdown(args.title).rstrip("\n"))
    for p in written:  # stdout carries only the table
        print(f"wrote {p}", file=sys.stderr)
    return 0
