# SPDX-License-Identifier: MIT
"""The one config round trip: nested frozen / unfrozen dataclasses with tuples, Optional fields, literals and
enums survive JSON; unknown keys and mistyped values are errors naming the dotted key and the file; dotted
replacement; field help from metadata and comments. The run configs of the project round-trip too."""

from __future__ import annotations

import dataclasses
import enum
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import pytest

from dreamwarp.config_io import (
    ConfigError,
    config_from_dict,
    config_to_dict,
    field_default,
    field_help,
    load_config_json,
    replace_fields,
    save_config_json,
)


class Colour(enum.Enum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True)
class Inner:
    hidden: tuple[int, ...] = (4, 8)  # widths of the hidden layers
    pair: tuple[int, float] = (1, 2.0)
    gain: float | None = None
    # the activation, written
    # over two lines
    activation: Literal["relu", "elu"] = "relu"


@dataclass
class Outer:
    name: str = "x"
    lr: float = 1e-3
    steps: int = field(default=3, metadata={"help": "how many steps"})
    flag: bool = False
    colour: Colour = Colour.RED
    tags: list[str] = field(default_factory=list)
    table: dict[str, int] = field(default_factory=dict)
    where: Optional[Path] = None  # noqa: UP045 - the old spelling must work too
    inner: Inner = field(default_factory=Inner)
    maybe: Inner | None = None

    def __post_init__(self) -> None:
        if self.steps < 0:
            raise ValueError(f"steps must be >= 0, got {self.steps}")


def test_round_trip_of_every_kind_of_field(tmp_path):
    cfg = Outer(name="y", lr=2.5, steps=7, flag=True, colour=Colour.BLUE, tags=["a", "b"], table={"k": 1}, where=tmp_path,
                inner=Inner(hidden=(16,), pair=(3, 0.5), gain=0.01, activation="elu"), maybe=Inner())
    d = config_to_dict(cfg)
    assert d["colour"] == "blue" and d["inner"]["hidden"] == [16] and d["where"] == str(tmp_path) and d["maybe"]["gain"] is None
    path = save_config_json(tmp_path / "config.json", cfg)
    assert not list(tmp_path.glob("*.tmp"))
    back = load_config_json(Outer, path)
    assert back == cfg
    assert isinstance(back.inner.hidden, tuple) and isinstance(back.inner.pair, tuple) and isinstance(back.where, Path)
    assert back.colour is Colour.BLUE
    # an int where a float is declared is a float after reading; missing keys take the defaults
    partial = config_from_dict(Outer, {"lr": 1, "inner": {"hidden": [2, 2]}})
    assert partial.lr == 1.0 and isinstance(partial.lr, float) and partial.inner == Inner(hidden=(2, 2)) and partial.steps == 3


@pytest.mark.parametrize("data, message", [
    ({"lr_": 1.0}, r"c.json: unknown key lr_ \(Outer has colour, flag, inner, lr, maybe, name, steps, table, tags, where\)"),
    ({"inner": {"hiden": [1]}}, r"c.json: unknown key inner.hiden \(Inner has"),
    ({"maybe": {"x": 1, "y": 2}}, r"unknown keys maybe.x, maybe.y"),
    ({"steps": "3"}, r"c.json: steps must be an integer, got a string \"3\""),
    ({"steps": 2.5}, r"steps must be an integer, got a number 2.5"),
    ({"steps": True}, r"steps must be an integer, got a boolean true"),
    ({"flag": 1}, r"flag must be true or false, got an integer 1"),
    ({"lr": "fast"}, r"lr must be a number"),
    ({"name": None}, r"name must be a string, got null"),
    ({"inner": {"hidden": [1, "2"]}}, r"inner.hidden\[1\] must be an integer"),
    ({"inner": {"hidden": 4}}, r"inner.hidden must be a list"),
    ({"inner": {"pair": [1]}}, r"inner.pair must have 2 entries"),
    ({"inner": {"gain": "big"}}, r"inner.gain must be a number, got a string"),
    ({"inner": {"activation": "tanh"}}, r"inner.activation must be one of 'relu', 'elu', got a string \"tanh\""),
    ({"colour": "green"}, r"colour must be one of 'red', 'blue'"),
    ({"tags": ["a", 3]}, r"tags\[1\] must be a string"),
    ({"table": {"k": "v"}}, r"table.k must be an integer"),
    ({"inner": [1, 2]}, r"inner must be a JSON object of Inner fields, got a list"),
    ({"steps": -1}, r"c.json: steps must be >= 0, got -1"),  # the dataclass's own check, with the file
])
def test_errors_name_the_key_and_the_file(data, message):
    with pytest.raises(ConfigError, match=message):
        config_from_dict(Outer, data, where="/runs/a/c.json")


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="none.json"):
        load_config_json(Outer, tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(ConfigError, match=r"bad.json: malformed JSON"):
        load_config_json(Outer, tmp_path / "bad.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ConfigError, match=r"list.json: the config must be a JSON object of Outer fields, got a list"):
        load_config_json(Outer, tmp_path / "list.json")
    (tmp_path / "typo.json").write_text(json.dumps({"inner": {"gian": 1.0}}))
    with pytest.raises(ConfigError, match=f"{tmp_path / 'typo.json'}: unknown key inner.gian"):
        load_config_json(Outer, tmp_path / "typo.json")
    assert issubclass(ConfigError, ValueError)  # the CLI shows it as one error line


def test_replace_fields_sets_dotted_fields_of_frozen_sections():
    cfg = Outer()
    new = replace_fields(cfg, {"steps": 9, "inner.gain": 0.5, "inner.hidden": (1,)})
    assert new.steps == 9 and new.inner == Inner(hidden=(1,), gain=0.5) and cfg.inner == Inner()
    assert replace_fields(cfg, {}) is cfg
    with pytest.raises(KeyError, match="Outer has no field 'inner.gian'"):
        replace_fields(cfg, {"inner.gian": 1})
    with pytest.raises(KeyError, match="no field 'stpes'"):
        replace_fields(cfg, {"stpes": 1})
    with pytest.raises(KeyError, match="not a config section"):
        replace_fields(cfg, {"lr.x": 1})


def test_field_help_and_defaults():
    assert field_help(Outer, "steps") == "how many steps"
    assert field_help(Outer, "inner.hidden") == "widths of the hidden layers"
    assert field_help(Outer, "inner.activation") == "the activation, written over two lines"
    assert field_help(Outer, "inner.pair") is None
    assert field_default(Outer, "inner.hidden") == (4, 8) and field_default(Outer, "tags") == []
    with pytest.raises(KeyError, match="no field 'inner.nope'"):
        field_help(Outer, "inner.nope")


def test_the_project_run_configs_round_trip(tmp_path):
    from dreamwarp.learn.runners.teacher import TeacherRunConfig
    from dreamwarp.models.wm_config import preset

    teacher = TeacherRunConfig.from_preset("gpu", object_name="largebox", subjects=["sub2"], time_limit_s=60.0)
    teacher = replace_fields(teacher, {"network.actor_output_gain": 0.01})
    back = load_config_json(TeacherRunConfig, save_config_json(tmp_path / "t.json", teacher))
    assert back == teacher and isinstance(back.network.actor_hidden, tuple)
    wm = dataclasses.replace(preset("tiny", action_dim=7), compile=True)
    wm.rssm.action_clip = None
    assert load_config_json(type(wm), save_config_json(tmp_path / "w.json", wm)) == wm
