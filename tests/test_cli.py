# SPDX-License-Identifier: MIT
"""The CLI: every verb registers; a verb whose import fails leaves the others usable."""

import builtins

import pytest

from dreamwarp import cli


def test_all_verbs_registered():
    parser = cli.build_parser()
    verbs = set(parser._subparsers._group_actions[0].choices)
    assert {"data", "humanoid", "replay", "scene", "train-teacher", "eval", "train-wm", "eval-wm", "bench"} <= verbs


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
