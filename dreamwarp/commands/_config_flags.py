# SPDX-License-Identifier: MIT
"""Command-line flags derived from run-config dataclasses, in one place.

A command lists the fields it exposes; each becomes one flag whose type, choices, list-ness and help come
from the dataclass (annotation, ``Literal`` / enum values, ``field(metadata={"help": ...})`` or the field's
source comment) unless the :class:`Flag` says otherwise::

    add_config_flags(p, TeacherRunConfig, [Flag("data", type=absolute), Flag("num_envs", type=positive_int),
                                           Flag("ppo.learning_rate", type=positive_float)], names=FLAGS)
    ...
    given = overrides_from_args(args, TeacherRunConfig)   # {"data": "/abs/clips", "ppo.learning_rate": 1e-4}
    cfg = replace_fields(TeacherRunConfig.from_preset("tiny"), given)

* the flag name is ``names[field]`` when given (e.g. ``{"object_name": "--object"}``), else ``--`` + the last
  part of the field with dashes (``ppo.learning_rate`` -> ``--learning-rate``);
* the argparse dest of a top-level field is the field name (``args.object_name``), of a nested one the flag
  name (``--lr`` -> ``args.lr``), so command code and other flags keep their names;
* the argparse default is None (not given; the preset or the saved run decides) unless the flag sets one or
  ``add_config_flags(..., field_defaults=True)`` takes the dataclass defaults;
* argparse types reject bad values with one usage line (``dreamwarp.commands._args`` types, :func:`integer`,
  :func:`number`); bool fields are ``--x / --no-x``; ``list[str]`` fields repeat (``--subject a --subject b``).

The resumable training verbs (train-teacher, train-student, train-dreamer) share the flags of what they track
(:func:`task_flags`), of their size (:func:`size_flags`) and of their loop (:func:`run_flags`: ``--segments``,
``--time-limit``, ``--save-interval``, ``--save-every``), ``--resume`` /
``--overwrite`` (:func:`add_run_flags`) and how a config comes of them (:func:`run_config_from_args`: the preset with
the given settings, or with ``--resume`` the saved run's, of which only the resumable settings may change).

A config class whose module is expensive to import (``TeacherRunConfig`` pulls in the simulator) is read
only when its verb runs: :func:`defer_flags` adds the flags the first time that parser parses or prints
help, so ``dreamwarp <other verb>`` never imports it.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import math
import sys
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dreamwarp.config_io import field_default, field_help, field_type

_REGISTRY = "_config_flags"  # the parser default that lists (config class, dotted field, dest) of the registered flags


@dataclass(frozen=True)
class Flag:
    """One config field exposed as a flag; every setting left None is derived from the dataclass."""

    field: str  # dotted field of the config class ("ppo.learning_rate")
    name: str | None = None  # the flag ("--lr"); default: names[field], else "--" + last part with dashes
    type: Callable[[str], Any] | None = None  # argparse type; default from the annotation
    help: str | None = None  # default: the field's metadata["help"] or source comment
    default: Any = None  # argparse default; None = not given (unless field_defaults)
    choices: Sequence[Any] | None = None  # default: the Literal / enum values of the annotation
    required: bool = False


def integer(text: str) -> int:
    """Any integer (seeds)."""
    try:
        return int(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from e


def number(text: str) -> float:
    """Any finite number."""
    try:
        v = float(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from e
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return v


def flag_name(field: str, names: Mapping[str, str] | None = None) -> str:
    """The flag of a dotted field: ``names[field]``, else ``--`` + its last part with dashes."""
    if names and field in names:
        return names[field]
    return "--" + field.split(".")[-1].replace("_", "-")


def add_config_flags(parser: argparse.ArgumentParser, cls: type, flags: Sequence[Flag | str], *,
                     names: Mapping[str, str] | None = None, field_defaults: bool = False) -> None:
    """Add one flag per entry of ``flags`` (a :class:`Flag` or a dotted field name) of the dataclass ``cls``.

    ``names`` maps fields to flag names where they are not the default; ``field_defaults`` makes the
    dataclass defaults the argparse defaults (shown in the help) instead of None."""
    registry = list(parser.get_default(_REGISTRY) or [])
    for spec in flags:
        spec = Flag(spec) if isinstance(spec, str) else spec
        _, _, tp = field_type(cls, spec.field)  # KeyError naming a field the class lacks
        name = spec.name or flag_name(spec.field, names)
        dest = spec.field if "." not in spec.field else name.lstrip("-").replace("-", "_")
        kwargs: dict[str, Any] = {"dest": dest, "help": spec.help or field_help(cls, spec.field)}
        default = spec.default
        if default is None and field_defaults:
            d = field_default(cls, spec.field)
            default = None if d is dataclasses.MISSING else d
        base = _strip_optional(tp)
        origin = typing.get_origin(base)
        if base is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif origin is list:
            item = (typing.get_args(base) or (str,))[0]
            kwargs.update(action="append", type=spec.type or _scalar_type(item, spec.field))
        else:
            choices = spec.choices if spec.choices is not None else _choices(base)
            if choices is not None:
                kwargs["choices"] = list(choices)
            kwargs["type"] = spec.type or _scalar_type(base, spec.field)
        if spec.required:
            kwargs["required"] = True
        else:
            kwargs["default"] = default
            if default is not None and kwargs["help"] and "default" not in kwargs["help"] and not isinstance(default, bool):
                kwargs["help"] += f" (default: {_shown(default)})"
        parser.add_argument(name, **kwargs)
        registry.append((cls, spec.field, dest))
    parser.set_defaults(**{_REGISTRY: registry})


def defer_flags(parser: argparse.ArgumentParser, populate: Callable[[argparse.ArgumentParser], None]) -> None:
    """Run ``populate(parser)`` (which adds flags) the first time ``parser`` parses arguments or formats its
    usage or help, instead of when the command line is built."""
    base = type(parser)
    if getattr(base, "_deferred_flags", False):  # already deferred once: chain the populate functions
        previous = parser._populate_flags  # type: ignore[attr-defined]
        parser._populate_flags = lambda p: (previous(p), populate(p))  # type: ignore[attr-defined]
        return

    class Deferred(base):  # type: ignore[misc, valid-type]
        _deferred_flags = True

        def _populate(self) -> None:
            todo = self.__dict__.pop("_populate_flags", None)
            if todo is not None:
                todo(self)

        def parse_known_args(self, *args: Any, **kwargs: Any) -> Any:  # parse_args and the parent's subparser action call it
            self._populate()
            return super().parse_known_args(*args, **kwargs)

        def format_usage(self) -> str:
            self._populate()
            return super().format_usage()

        def format_help(self) -> str:
            self._populate()
            return super().format_help()

    Deferred.__name__ = Deferred.__qualname__ = f"Deferred{base.__name__}"
    parser._populate_flags = populate  # type: ignore[attr-defined]
    parser.__class__ = Deferred


def overrides_from_args(args: argparse.Namespace, cls: type | None = None) -> dict[str, Any]:
    """The config values given on the command line: dotted field -> value, for the flags
    :func:`add_config_flags` registered (of ``cls`` only, when given); flags left at None are left out."""
    out: dict[str, Any] = {}
    for owner, field, dest in getattr(args, _REGISTRY, None) or []:
        if cls is not None and owner is not cls:
            continue
        value = getattr(args, dest, None)
        if value is not None:
            out[field] = value
    return out


def _strip_optional(tp: Any) -> Any:
    """X for ``X | None``; the annotation itself otherwise."""
    origin = typing.get_origin(tp)
    if origin is typing.Union or (sys.version_info >= (3, 10) and origin is types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def _choices(tp: Any) -> list[Any] | None:
    if typing.get_origin(tp) is typing.Literal:
        return list(typing.get_args(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return list(tp)
    return None


def _scalar_type(tp: Any, field: str) -> Callable[[str], Any]:
    if tp is int:
        return integer
    if tp is float:
        return number
    if tp is str or typing.get_origin(tp) is typing.Literal:
        return str
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        def parse(text: str, _tp: type[enum.Enum] = tp) -> enum.Enum:
            try:
                return _tp(text)
            except ValueError as e:
                raise argparse.ArgumentTypeError(f"{text!r} is not one of {', '.join(m.value for m in _tp)}") from e
        return parse
    raise TypeError(f"add_config_flags: field {field} of type {tp} needs an explicit Flag(type=...)")


def _shown(value: Any) -> str:
    return value.value if isinstance(value, enum.Enum) else str(value)


# ------------------------------------------------------------------------------ the resumable training verbs
OVERWRITE_HELP = "--out already holds a run: move it aside to OUT.old-<UTC time>"


def add_overwrite_flag(parser: argparse.ArgumentParser, help: str = OVERWRITE_HELP) -> None:
    """``--overwrite`` (``args.overwrite``): an existing run in ``--out`` is moved aside instead of refused."""
    parser.add_argument("--overwrite", action="store_true", help=help)


def task_flags() -> list[Flag]:
    """The flags of what a training verb's run tracks, in their order in every verb: ``--data``, ``--assets``,
    ``--scene`` (absolute paths), ``--object``, ``--subject`` (the fields ``data``, ``assets``, ``scene``,
    ``object_name``, ``subjects``)."""
    from dreamwarp.commands._args import absolute

    return [Flag("data", type=absolute), Flag("assets", type=absolute), Flag("scene", type=absolute), Flag("object_name"),
            Flag("subjects")]


def size_flags() -> list[Flag]:
    """``--device`` (default cpu), ``--num-envs``, ``--iterations`` and ``--seed`` of a training verb's run."""
    from dreamwarp.commands._args import device, positive_int

    return [Flag("device", type=device, default="cpu"), Flag("num_envs", type=positive_int),
            Flag("iterations", type=positive_int), Flag("seed")]


def run_flags(*, segments: str = "whole clips (default) or only their still phases",
              save_every: str = "600 for gpu-1k") -> list[Flag]:
    """The loop flags of the resumable training verbs (train-teacher, train-student, train-dreamer), last in their
    lists: ``--segments``, ``--time-limit``, ``--save-interval``, ``--save-every`` (the fields ``segments``,
    ``time_limit_s``, ``save_interval``, ``save_every_s`` every run config has). ``segments`` is that flag's help,
    ``save_every`` the presets that save every 10 minutes (the help's default)."""
    from dreamwarp.commands._args import nonneg_float, positive_int
    from dreamwarp.data.segments import SEGMENT_MODES

    return [
        Flag("segments", choices=SEGMENT_MODES, help=segments),
        Flag("time_limit_s", type=nonneg_float,
             help="wall-clock seconds: stop and save a checkpoint after the iteration that passes it"),
        Flag("save_interval", type=positive_int, help="save a checkpoint every K iterations (default: the preset's)"),
        Flag("save_every_s", type=nonneg_float,
             help=f"also save when S seconds passed since the last save (default: {save_every})"),
    ]


def add_run_flags(parser: argparse.ArgumentParser, cls: type, flags: Sequence[Flag | str], *,
                  names: Mapping[str, str], resumable: Sequence[str]) -> None:
    """A resumable training verb's flags: ``flags`` of the run config ``cls`` (:func:`add_config_flags`, flag names
    from ``names``), then ``--resume`` (its help lists the flags of the ``resumable`` fields, the only settings a
    resume may change) and ``--overwrite``. :func:`run_config_from_args` reads them back."""
    add_config_flags(parser, cls, flags, names=names)
    may_change = ", ".join(flag_name(k, names) for k in resumable)
    parser.add_argument("--resume", action="store_true",
                        help=f"continue the run in --out from its newest good checkpoint, with its saved settings (only "
                             f"{may_change} may change)")
    add_overwrite_flag(parser, OVERWRITE_HELP + " and start a new one")


def run_config_from_args(args: argparse.Namespace, cls: type, default_preset: str, *, names: Mapping[str, str],
                         path_fields: Sequence[str], resumable: Sequence[str] | None = None,
                         given: Mapping[str, Any] | None = None, from_preset: Callable[..., Any] | None = None) -> Any:
    """The run config of a training verb's parsed flags (:func:`add_run_flags`).

    ``given`` (default :func:`overrides_from_args` of ``cls``) are the settings on the command line. With
    ``args.resume``: the saved config of the run in ``args.out`` with them
    (:func:`~dreamwarp.learn.runners.teacher.resume_config`: only ``resumable`` ones, default
    :data:`~dreamwarp.learn.runners.run_settings.RESUMABLE`, may differ; a ``ResumeConflictError`` naming the flags of
    the others). Else ``from_preset`` (default ``cls.from_preset``) of ``--preset`` (else ``default_preset``) with
    the given top-level settings, then the dotted ones set."""
    from dreamwarp.config_io import replace_fields
    from dreamwarp.learn.runners.run_settings import RESUMABLE
    from dreamwarp.learn.runners.teacher import resume_config

    given = dict(overrides_from_args(args, cls) if given is None else given)
    if args.resume:
        return resume_config(args.out, given, cls=cls, resumable=tuple(RESUMABLE if resumable is None else resumable),
                             flags=dict(names), path_fields=tuple(path_fields))
    if given.get("data") is not None and given.get("assets") is None and "assets" in path_fields:
        from dreamwarp.commands._args import assets_near

        found = assets_near(None, given["data"])  # an ``assets`` folder next to the data, as eval / view / pipeline find
        if found is not None:
            given["assets"] = found
    top = {k: v for k, v in given.items() if "." not in k and k != "preset"}
    cfg = (from_preset or cls.from_preset)(given.get("preset", default_preset), **top)  # type: ignore[attr-defined]
    return replace_fields(cfg, {k: v for k, v in given.items() if "." in k})
