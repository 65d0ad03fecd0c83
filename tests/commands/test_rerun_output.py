# SPDX-License-Identifier: MIT
"""The one Rerun output choice of ``dreamwarp replay`` and ``dreamwarp view`` (dreamwarp/commands/_rerun_output.py)."""

from __future__ import annotations

import argparse

import pytest
import rerun as rr

from dreamwarp.cli import build_parser
from dreamwarp.commands._rerun_output import add_output_args, output_file, rerun_output
from dreamwarp.errors import UserError
from dreamwarp.viz import rerun_log as rl


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_output_args(p, "default.rrd")
    return p.parse_args(list(argv))


def test_the_default_file_only_without_a_viewer_option(tmp_path):
    assert output_file(parse(), "d.rrd") == "d.rrd"
    assert output_file(parse("--out", str(tmp_path / "x.rrd")), "d.rrd") == str(tmp_path / "x.rrd")
    assert output_file(parse("--serve"), "d.rrd") is None
    assert output_file(parse("--connect"), "d.rrd") is None and parse("--connect").connect == rl.DEFAULT_GRPC_URL
    with pytest.raises(UserError, match="expected a file name ending in .rrd"):
        output_file(parse("--out", str(tmp_path / "x.txt")), "d.rrd")


def test_viewer_options_exclude_each_other():
    with pytest.raises(SystemExit):
        parse("--spawn", "--serve")


def test_replay_and_view_take_the_same_options():
    verbs = {a.dest: a for a in build_parser()._subparsers._group_actions[0].choices["view"]._actions}
    replay = {a.dest: a for a in build_parser()._subparsers._group_actions[0].choices["replay"]._actions}
    for dest in ("out", "spawn", "connect", "serve"):
        assert verbs[dest].const == replay[dest].const and verbs[dest].nargs == replay[dest].nargs, dest


def test_the_file_is_named_only_when_the_recording_completes(tmp_path):
    good, bad = tmp_path / "good.rrd", tmp_path / "bad.rrd"
    with rerun_output(parse("--out", str(good)), str(good), "dreamwarp_test") as rec:
        rec.log("/note", rr.TextDocument("hello"), static=True)
    assert rl.read_rrd(good)["/note"].static["TextDocument:text"] == ["hello"]
    with pytest.raises(RuntimeError, match="boom"), rerun_output(parse("--out", str(bad)), str(bad), "dreamwarp_test"):
        raise RuntimeError("boom")
    assert not bad.exists() and not list(tmp_path.glob(".*partial*"))


def test_an_unreachable_viewer_is_a_user_error_naming_the_command():
    args = parse("--connect", "rerun+http://127.0.0.1:1/proxy")
    with pytest.raises(UserError, match="dreamwarp view: no Rerun viewer listening"), rerun_output(args, None, "dreamwarp_view"):
        pass
