"""Every command-line flag, from one declaration: a dataclass field and its metadata.

After hypercorn: a command's options are one frozen dataclass; :func:`opt`
declares a field that is also a flag (its help, its spelling, whether it is
required or positional, how its text is parsed), :func:`add_flags` makes the
parser's arguments from the fields, and :func:`from_args` builds the
dataclass from a parsed command line (over a ``--config FILE`` TOML table for
the run's roles: flags override only what they name). :func:`reuse` gives a
field of one options class to another, so a flag that several commands take
(``--base-port``, ``--signing-key``, ``--scenario``) is declared once.
:func:`write_options` writes options back as the TOML a child process reads.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable
from dataclasses import field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import tomli_w

from emulator.truth.config import build, read_toml

__all__ = ["add_flags", "from_args", "opt", "reuse", "write_options"]

T = TypeVar("T")


def opt(
    default: Any,
    help: str,
    *,
    flag: str | tuple[str, ...] | None = None,
    required: bool = False,
    positional: bool = False,
    parse: Callable[[str], Any] | None = None,
    choices: tuple[Any, ...] | None = None,
    metavar: str | None = None,
) -> Any:
    """A field that is also a command-line flag: ``--name`` from the field name, or
    ``flag`` (one or several spellings, the first the main one); ``required`` (its
    default is then only a placeholder), ``positional`` (an argument, not a flag),
    ``parse`` (the text into the field's value, e.g. a comma-separated list),
    ``choices`` (beside a Literal's own). A ``tuple[X, ...]`` field without ``parse``
    takes its flag several times."""
    meta = {"help": help, "flag": flag, "required": required, "positional": positional,
            "parse": parse, "choices": choices, "metavar": metavar}  # fmt: skip
    return field(default=default, metadata=meta)


def reuse(cls: type, name: str, **changes: Any) -> Any:
    """The field ``name`` of the options class ``cls``, declared once, for another class
    (``changes``: a different default or help)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    meta = {**f.metadata, **{k: v for k, v in changes.items() if k != "default"}}
    return field(default=changes.get("default", f.default), metadata=meta)


def _flags(f: dataclasses.Field[Any]) -> tuple[str, ...]:
    flag = f.metadata.get("flag") or "--" + f.name.replace("_", "-")
    return (flag,) if isinstance(flag, str) else tuple(flag)


def _base_type(tp: Any) -> Any:
    """``X | None`` -> X."""
    if get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        return args[0]
    return tp


def _help(f: dataclasses.Field[Any]) -> str:
    text = str(f.metadata.get("help") or "")
    if f.metadata.get("required") or f.metadata.get("positional"):
        return text
    if "default" not in text.lower() and f.default not in (None, dataclasses.MISSING, ()):
        # the flag's own default is None (a config file may set it); say the option's
        shown = "on" if f.default is True else "off" if f.default is False else f.default
        text = f"{text} (default: {shown})"
    return text


def _kwargs(f: dataclasses.Field[Any], tp: Any, config: bool) -> dict[str, Any]:
    """argparse's keywords for the field ``f`` of type ``tp``: a switch that is off by
    default is ``--name`` alone, unless a config file may turn it on (then ``--no-name``
    too)."""
    meta = f.metadata
    kw: dict[str, Any] = {"help": _help(f)}
    if meta.get("metavar"):
        kw["metavar"] = meta["metavar"]
    parse = meta.get("parse")
    if parse is not None:
        kw["type"] = parse
    elif tp is bool:
        off = f.default is False and not config
        kw["action"] = "store_true" if off else argparse.BooleanOptionalAction
    elif get_origin(tp) is Literal:
        choices = get_args(tp)
        kw["choices"], kw["type"] = choices, type(choices[0])
    elif get_origin(tp) is tuple:
        kw["action"], kw["type"] = "append", get_args(tp)[0]
    else:
        kw["type"] = tp
    if meta.get("choices"):
        kw["choices"] = meta["choices"]
    return kw


def add_flags(parser: argparse.ArgumentParser, cls: type, *, config: bool = False) -> None:
    """One argument per option of ``cls`` (and ``--config FILE`` with ``config``); every
    flag's default is None, so that only what the command line names overrides."""
    if config:
        parser.add_argument("--config", type=Path, default=None, help="options TOML file")
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if "help" not in f.metadata:
            continue  # not a flag
        kw = _kwargs(f, _base_type(hints[f.name]), config)
        if f.metadata.get("positional"):
            if f.default is not None:
                kw["nargs"] = "?"
            parser.add_argument(f.name, default=None, **kw)
            continue
        kw.update(dest=f.name, default=None)
        if f.metadata.get("required"):
            kw["required"] = True
        parser.add_argument(*_flags(f), **kw)


def from_args(cls: type[T], args: argparse.Namespace) -> T:
    """The options of ``cls``: the ``--config`` file (if the parser has one), then the
    flags given."""
    table: dict[str, object] = {}
    source = "command line"
    config = getattr(args, "config", None)
    if config is not None:
        table = read_toml(config)
        source = str(config)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    given = {n: v for n, v in vars(args).items() if n in names and v is not None}
    return build(cls, table, source=source, overrides=given)


def write_options(opts: object, path: Path, cls: type) -> Path:
    """Write the fields of ``cls`` from ``opts`` as TOML (None left out): a child's --config."""
    table: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        v = getattr(opts, f.name)
        if v is not None:
            table[f.name] = str(v) if isinstance(v, Path) else v
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(tomli_w.dumps(table).encode())
    return path
