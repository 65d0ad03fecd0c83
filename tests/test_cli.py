# SPDX-License-Identifier: MIT
"""The CLI: every verb and sub-verb registers and parses --help, the README names them; a verb whose
import fails leaves the others usable."""

import argparse
import builtins
import re
from pathlib import Path

import pytest

from dreamwarp import cli

VERBS = {  # verb -> its sub-verbs
    "data": {"check", "synth"}, "humanoid": {"fk-error"}, "replay": set(), "scene": {"author", "check", "humanoid"},
    "train-teacher": set(), "train-generalist": set(), "eval": set(), "retarget": set(), "view": set(), "record-rollouts": set(),
    "train-wm": set(), "train-student": set(), "train-dreamer": set(), "eval-wm": set(), "export": set(), "presets": set(), "table": set(),
    "pipeline": set(), "demo": set(),
    "bench": {"sim", "pd-replay", "env", "render", "wm", "train", "student", "onnx"},
}


def _sub_verbs(parser) -> dict:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return subs[0].choices if subs else {}


def test_every_verb_is_registered_and_parses_its_help(capsys):
    parser = cli.build_parser()
    verbs = _sub_verbs(parser)
    assert {v: set(_sub_verbs(p)) for v, p in verbs.items()} == VERBS
    for verb, subs in VERBS.items():
        for argv in [[verb]] + [[verb, s] for s in sorted(subs)]:
            with pytest.raises(SystemExit) as e:
                parser.parse_args(argv + ["--help"])
            assert e.value.code == 0, argv
            assert "usage: dreamwarp " + " ".join(argv) in capsys.readouterr().out


def test_readme_commands_table_names_registered_verbs():
    """Every ``dreamwarp VERB [SUB]`` in the README's commands table exists (and every verb is documented)."""
    table = (Path(__file__).resolve().parents[1] / "README.md").read_text().split("## Commands", 1)[1].split("\n## ", 1)[0]
    named = re.findall(r"`dreamwarp ([a-z-]+)(?: ([a-z|-]+))?", table)
    assert {verb for verb, _ in named} == set(VERBS)
    for verb, sub in named:
        for s in filter(None, sub.split("|")):
            if VERBS[verb]:
                assert s in VERBS[verb], (verb, s)


def test_missing_dependency_disables_only_its_verb(monkeypatch, capsys):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    import sys

    for mod in [m for m in sys.modules if m.startswith(("dreamwarp.commands.replay", "dreamwarp.viz"))]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setattr(builtins, "__import__", fake_import)
    assert cli.main(["replay", "--out", "x.rrd"]) == 2
    assert "cannot run here" in capsys.readouterr().err
    monkeypatch.setattr(builtins, "__import__", real_import)
    # the other verbs still parse and run
    assert cli.main(["humanoid", "fk-error", "--json"]) == 0
    assert '"mean"' in capsys.readouterr().out


def test_unknown_verb_exits():
    with pytest.raises(SystemExit):
        cli.main(["no-such-verb"])
