# SPDX-License-Identifier: MIT
"""One strict round trip between config dataclasses and JSON: ``config.json`` of every run.

* :func:`config_to_dict` turns a (nested, frozen or not) dataclass into JSON-ready values: tuples become
  lists, enums their values, paths strings.
* :func:`config_from_dict` is its inverse for a given dataclass type, checked against the field types
  (nested dataclasses, ``tuple[int, ...]`` / fixed tuples, ``list[X]``, ``dict[str, X]``, ``X | None``,
  ``Literal[...]``, enums, ``Path``, bool / int / float / str): an unknown key or a value of the wrong type
  is a :class:`ConfigError` naming the dotted key and the file (``where``). Keys that are missing take
  the field's default, so a config written before a field was added still reads.
* :func:`save_config_json` / :func:`load_config_json` write (atomically) and read a config file.
* :func:`replace_fields` sets dotted fields (``{"ppo.learning_rate": 1e-4}``) of nested frozen dataclasses.
* :func:`field_help` is a field's documentation: ``metadata["help"]``, else its source comment.

Example::

    cfg = load_config_json(TeacherRunConfig, run / "config.json")   # ConfigError: ".../config.json: unknown key ppo.lr ..."
    cfg = replace_fields(cfg, {"iterations": 500, "ppo.learning_rate": 1e-4})
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import inspect
import json
import os
import re
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")
_NoneType = type(None)


class ConfigError(ValueError):
    """A config file or dict that does not fit its dataclass; the message names the file and the dotted key."""


# ------------------------------------------------------------------------------------------ to JSON
def config_to_dict(config: Any) -> Any:
    """Dataclasses (nested), dicts, lists / tuples, enums and paths -> JSON-ready values."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return {f.name: config_to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, dict):
        return {str(k): config_to_dict(v) for k, v in config.items()}
    if isinstance(config, (list, tuple)):
        return [config_to_dict(v) for v in config]
    if isinstance(config, enum.Enum):
        return config_to_dict(config.value)
    if isinstance(config, Path):
        return str(config)
    if config is None or isinstance(config, (bool, int, float, str)):
        return config
    raise TypeError(f"config value of type {type(config).__name__} cannot be written as JSON")


def config_to_json(config: Any) -> str:
    """The JSON text of a config (sorted keys, indented, trailing newline) as every run writes it."""
    return json.dumps(config_to_dict(config), indent=2, sort_keys=True) + "\n"


def save_config_json(path: str | Path, config: Any) -> Path:
    """Write ``config`` as JSON to ``path`` atomically (temp file, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(config_to_json(config).encode())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


# ------------------------------------------------------------------------------------------ from JSON
def load_config_json(cls: type[T], path: str | Path) -> T:
    """Read a config file written by :func:`save_config_json` into ``cls``: FileNotFoundError when it is
    missing, :class:`ConfigError` naming the file for malformed JSON, unknown keys or mistyped values."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such config file")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: malformed JSON ({e})") from e
    return config_from_dict(cls, data, where=path)


def config_from_dict(cls: type[T], data: Any, *, where: str | Path = "") -> T:
    """The ``cls`` instance a :func:`config_to_dict` dict describes, checked strictly (see the module doc).

    ``where`` (a file or a description) starts every error message."""
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise TypeError(f"config_from_dict: {cls!r} is not a dataclass type")
    return _dataclass(cls, data, str(where) if where else cls.__name__, "")


def _dataclass(cls: type, data: Any, where: str, key: str) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: {key or 'the config'} must be a JSON object of {cls.__name__} fields, got {_shown(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(str(k) for k in data if k not in fields)
    if unknown:
        shown = ", ".join(_dotted(key, k) for k in unknown)
        raise ConfigError(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {shown} "
                          f"({cls.__name__} has {', '.join(sorted(fields))})")
    hints = _hints(cls)
    kwargs = {}
    for name, value in data.items():
        f = fields[name]
        if not f.init:  # derived in __post_init__; written for reading only
            continue
        kwargs[name] = _value(hints.get(name, Any), value, where, _dotted(key, name))
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:  # the dataclass's own checks (__post_init__), a missing required field
        raise ConfigError(f"{where}: {key + ': ' if key else ''}{e}") from e


def _value(tp: Any, value: Any, where: str, key: str) -> Any:
    """``value`` (from JSON) as an instance of the annotation ``tp``; ConfigError naming ``key`` otherwise."""
    if tp is Any or tp is object:
        return value
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union or (sys.version_info >= (3, 10) and origin is types.UnionType):
        if value is None and _NoneType in args:
            return None
        options = [a for a in args if a is not _NoneType]
        errors = []
        for a in options:
            try:
                return _value(a, value, where, key)
            except ConfigError as e:
                errors.append(e)
        if len(options) == 1:
            raise errors[0]
        raise ConfigError(f"{where}: {key} must be {' or '.join(_type_name(a) for a in args)}, got {_shown(value)}")
    if origin is typing.Literal:
        if not any(a == value and type(a) is type(value) for a in args):  # (True is not the literal 1)
            raise ConfigError(f"{where}: {key} must be one of {', '.join(repr(a) for a in args)}, got {_shown(value)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: {key} must be a list ({_type_name(tp)}), got {_shown(value)}")
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise ConfigError(f"{where}: {key} must have {len(args)} entries ({_type_name(tp)}), got {len(value)}")
            return tuple(_value(a, v, where, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        item = args[0] if args else Any
        items = [_value(item, v, where, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: {key} must be a JSON object, got {_shown(value)}")
        vt = args[1] if len(args) == 2 else Any
        return {k: _value(vt, v, where, f"{key}.{k}") for k, v in value.items()}
    if tp in (list, tuple):
        return _value(list[Any] if tp is list else tuple[Any, ...], value, where, key)
    if isinstance(tp, type):
        if dataclasses.is_dataclass(tp):
            return _dataclass(tp, value, where, key)
        if issubclass(tp, enum.Enum):
            try:
                return tp(value)
            except ValueError as e:
                raise ConfigError(f"{where}: {key} must be one of {', '.join(repr(m.value) for m in tp)}, "
                                  f"got {_shown(value)}") from e
        if tp is bool:
            if isinstance(value, bool):
                return value
        elif tp is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
        elif tp is float:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
        elif tp is str:
            if isinstance(value, str):
                return value
        elif issubclass(tp, Path):
            if isinstance(value, str):
                return tp(value)
        elif isinstance(value, tp):
            return value
        raise ConfigError(f"{where}: {key} must be {_type_name(tp)}, got {_shown(value)}")
    return value  # an annotation this reader does not model (a TypeVar, a Protocol): taken as it is


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """Resolved field annotations; one that cannot be resolved (a name imported only for type checking) is Any."""
    try:
        return typing.get_type_hints(cls)
    except (NameError, TypeError):
        out: dict[str, Any] = {}
        module = sys.modules.get(cls.__module__)
        ns = dict(vars(module)) if module is not None else {}
        for f in dataclasses.fields(cls):
            try:
                out[f.name] = eval(f.type, ns) if isinstance(f.type, str) else f.type
            except Exception:  # noqa: BLE001
                out[f.name] = Any
        return out


def _dotted(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _type_name(tp: Any) -> str:
    if tp is _NoneType:
        return "null"
    if isinstance(tp, type) and not typing.get_args(tp):
        return {"int": "an integer", "float": "a number", "str": "a string", "bool": "true or false"}.get(tp.__name__, tp.__name__)
    return str(tp).replace("typing.", "")


def _shown(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (str, int, float, bool, type(None))) else type(value).__name__
    kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string", type(None): "null",
            list: "a list", dict: "an object"}.get(type(value), type(value).__name__)
    return f"{kind} {text}" if isinstance(value, (str, int, float, bool)) else kind


# ------------------------------------------------------------------------------------------ editing
def replace_fields(config: T, changes: Mapping[str, Any]) -> T:
    """A copy of ``config`` with dotted fields set (``{"ppo.learning_rate": 1e-4, "iterations": 9}``); a key that
    names no field is a KeyError naming it."""
    return _replace(config, changes, type(config).__name__, "")


def _replace(config: Any, changes: Mapping[str, Any], root: str, prefix: str) -> Any:
    nested: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    names = {f.name for f in dataclasses.fields(config)}
    for k, v in changes.items():
        head, _, rest = k.partition(".")
        if head not in names:
            raise KeyError(f"{root} has no field {_dotted(prefix, k)!r}")
        if rest:
            nested.setdefault(head, {})[rest] = v
        else:
            top[head] = v
    for head, sub in nested.items():
        inner = top.get(head, getattr(config, head))
        if not dataclasses.is_dataclass(inner):
            raise KeyError(f"{root}.{_dotted(prefix, head)} is not a config section, so "
                           f"{_dotted(prefix, head)}.{next(iter(sub))} names no field")
        top[head] = _replace(inner, sub, root, _dotted(prefix, head))
    return dataclasses.replace(config, **top) if top else config


def field_type(cls: type, dotted: str) -> tuple[type, dataclasses.Field, Any]:
    """(owning dataclass, its Field, resolved annotation) of a dotted field of ``cls``; KeyError naming it."""
    owner, parts = cls, dotted.split(".")
    for i, name in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(owner)}
        if name not in fields:
            raise KeyError(f"{cls.__name__} has no field {dotted!r}")
        tp = _hints(owner).get(name, Any)
        if i == len(parts) - 1:
            return owner, fields[name], tp
        if not (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
            raise KeyError(f"{cls.__name__}.{'.'.join(parts[:i + 1])} is not a config section")
        owner = tp
    raise KeyError(dotted)  # pragma: no cover - the loop returns


def field_default(cls: type, dotted: str) -> Any:
    """The default of a dotted field (``dataclasses.MISSING`` when it has none)."""
    _, f, _ = field_type(cls, dotted)
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def field_help(cls: type, dotted: str) -> str | None:
    """A field's documentation: ``field(metadata={"help": ...})``, else the comment on its line of the class
    source (``name: int = 3  # the help``), else the comment lines right above it; None without either."""
    owner, f, _ = field_type(cls, dotted)
    if f.metadata.get("help"):
        return str(f.metadata["help"])
    return _source_comments(owner).get(f.name)


_FIELD_LINE = re.compile(r"^\s*([A-Za-z_]\w*)\s*:")


@functools.cache
def _source_comments(cls: type) -> dict[str, str]:
    try:
        lines, _ = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}
    out: dict[str, str] = {}
    above: list[str] = []
    for line in lines[1:]:
        stripped = line.strip()
        if stripped.startswith("#"):
            above.append(stripped.lstrip("#").strip())
            continue
        m = _FIELD_LINE.match(line)
        if m and "#" in line and not stripped.startswith(("def ", "@")):
            out[m.group(1)] = _comment(line)
        elif m and above:
            out[m.group(1)] = " ".join(above)
        above = []
    return {k: v for k, v in out.items() if v}


def _comment(line: str) -> str:
    """The trailing comment of a source line (a '#' outside string quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            return line[i + 1:].strip()
    return ""
