"""Typed, frozen configuration from TOML.

One generic loader turns a parsed TOML table into a tree of frozen dataclasses.
Every error is a :class:`ConfigError` that names the file, the key path (for
example ``members[2].start_ecef_km``) and what was expected, so a user can fix
the file without reading this code.

Supported field types: ``bool``, ``int``, ``float`` (an int is accepted),
``str``, ``Path`` (a string), ``Literal[...]`` of strings, ``tuple[float, ...]`` / ``tuple[float,
float, float]``, nested dataclasses, ``tuple[Dataclass, ...]`` (a TOML array of
tables), an ``enum.Enum`` (by its values), ``Mapping[str, object]`` (a free table,
kept as parsed: an estimator's own options) and ``X | None`` for optional fields
with a default.
"""

from __future__ import annotations

import dataclasses
import enum
import stat
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal, TypeVar, get_args, get_origin

T = TypeVar("T")

__all__ = [
    "ConfigError",
    "build",
    "load_toml",
    "non_negative",
    "positive",
    "read_extended",
    "read_toml",
]


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")


def positive(config: object, *names: str) -> None:
    """ConfigError naming the first of the fields ``names`` of ``config`` not > 0 (NaN
    included); None is left to the field's own meaning (a default)."""
    for name in names:
        v = getattr(config, name)
        if v is not None and not v > 0.0:
            raise ConfigError("", name, f"expected > 0, got {v}")


def non_negative(config: object, *names: str) -> None:
    """ConfigError naming the first of the fields ``names`` of ``config`` not >= 0 (NaN
    included); None is left to the field's own meaning (a default)."""
    for name in names:
        v = getattr(config, name)
        if v is not None and not v >= 0.0:
            raise ConfigError("", name, f"expected >= 0, got {v}")


def _describe(value: object) -> str:
    if isinstance(value, bool):
        return f"boolean {value!r}"
    if isinstance(value, int | float):
        return f"number {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return f"array of {len(value)}"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _scalar(tp: Any, value: object) -> tuple[bool, object, str]:
    """(accepted, converted, expectation) of a scalar field type."""
    plain_number = isinstance(value, int | float) and not isinstance(value, bool)
    table: dict[Any, tuple[bool, Callable[[Any], object], str]] = {
        bool: (isinstance(value, bool), bool, "a boolean"),
        int: (isinstance(value, int) and not isinstance(value, bool), int, "an integer"),
        float: (plain_number, float, "a number"),
        str: (isinstance(value, str), str, "a string"),
        Path: (isinstance(value, str), Path, "a string"),
    }
    if tp not in table:
        raise TypeError(f"unsupported config field type {tp!r}")
    ok, convert, expected = table[tp]
    return ok, convert(value) if ok else None, expected


def _convert_tuple(args: tuple[Any, ...], value: object, source: str, path: str) -> object:
    if not isinstance(value, list):
        raise ConfigError(source, path, f"expected an array, got {_describe(value)}")
    if args[-1] is Ellipsis:  # tuple[X, ...]
        return tuple(_convert(args[0], v, source, f"{path}[{i}]") for i, v in enumerate(value))
    if len(value) != len(args):
        raise ConfigError(
            source, path, f"expected an array of {len(args)} values, got {len(value)}"
        )
    return tuple(
        _convert(a, v, source, f"{path}[{i}]")
        for i, (a, v) in enumerate(zip(args, value, strict=True))
    )


def _convert_free(tp: Any, value: object, source: str, path: str) -> object:
    """An enum member by its value, or a free table (an estimator's options) as parsed."""
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        by_value = {m.value: m for m in tp}
        if value not in by_value:
            allowed = ", ".join(repr(c) for c in by_value)
            raise ConfigError(source, path, f"expected one of {allowed}, got {_describe(value)}")
        return by_value[value]
    if not isinstance(value, dict):
        raise ConfigError(source, path, f"expected a table, got {_describe(value)}")
    return MappingProxyType(dict(value))


def _convert(tp: Any, value: object, source: str, path: str) -> object:
    origin = get_origin(tp)
    if origin is typing.Union or origin is types.UnionType:
        members = [a for a in get_args(tp) if a is not type(None)]
        if len(members) != 1:
            raise TypeError(f"unsupported union {tp!r}")
        return None if value is None else _convert(members[0], value, source, path)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            allowed = ", ".join(repr(c) for c in choices)
            raise ConfigError(source, path, f"expected one of {allowed}, got {_describe(value)}")
        return value
    if origin is tuple:
        return _convert_tuple(get_args(tp), value, source, path)
    if (isinstance(tp, type) and issubclass(tp, enum.Enum)) or origin in (dict, Mapping):
        return _convert_free(tp, value, source, path)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise ConfigError(source, path, f"expected a table, got {_describe(value)}")
        # a table whose tag names its class (a fault's kind), or a plain one
        build_one = _build_variant if hasattr(tp, "variant_tag") else _build
        return build_one(tp, value, source, path)
    ok, converted, expected = _scalar(tp, value)
    if not ok:
        raise ConfigError(source, path, f"expected {expected}, got {_describe(value)}")
    return converted


def _build(
    cls: type[T],
    table: dict[str, object],
    source: str,
    path: str,
    overrides: dict[str, object] | None = None,
) -> T:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(source, _join(path, unknown[0]), f"unknown key (known keys: {known})")
    kwargs: dict[str, object] = {}
    for name, field in fields.items():
        key = _join(path, name)
        if name not in table:
            if overrides and name in overrides:
                continue
            no_default = (
                field.default is dataclasses.MISSING
                and field.default_factory is dataclasses.MISSING
            )
            if no_default:
                raise ConfigError(source, key, f"missing key (expected {_type_name(hints[name])})")
            continue
        kwargs[name] = _convert(hints[name], table[name], source, key)
    kwargs.update(overrides or {})
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # Re-anchor a validation error raised in __post_init__ at this table's path.
        raise ConfigError(source, _join(path, exc.key), exc.message) from None


def _build_variant(tp: Any, table: dict[str, object], source: str, path: str) -> object:
    """The class ``table[tp.variant_tag]`` names among ``tp.variants()``, built from the rest."""
    tag = tp.variant_tag
    variants = tp.variants()
    name = table.get(tag)
    if name not in variants:
        allowed = ", ".join(repr(k) for k in variants)
        got = "nothing" if name is None else _describe(name)
        raise ConfigError(source, _join(path, tag), f"expected one of {allowed}, got {got}")
    rest = {k: v for k, v in table.items() if k != tag}
    return _build(variants[name], rest, source, path)


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is tuple:
        return "an array"
    if origin is Literal:
        return "one of " + ", ".join(repr(c) for c in get_args(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in tp)
    if dataclasses.is_dataclass(tp):
        return "a table"
    return {float: "a number", int: "an integer", str: "a string", bool: "a boolean"}.get(
        tp, str(tp)
    )


def build(
    cls: type[T],
    table: dict[str, object],
    *,
    source: str,
    overrides: dict[str, object] | None = None,
) -> T:
    """Build the dataclass ``cls`` from a parsed table; errors name ``source``.

    ``overrides`` are values already of the fields' types (from command-line
    flags): they win over the table, and ``cls`` is built once, with both.
    """
    return _build(cls, table, source, "", overrides)


#: A scenario file is at most this big (a scenario is a few kB; this keeps /dev/zero out).
MAX_TOML_BYTES = 1 << 20


def read_toml(path: str | Path, *, source: str = "", key: str = "") -> dict[str, object]:
    """Parse a TOML file; a missing, invalid, oversized or not regular file (a directory,
    a FIFO, a device) is a :class:`ConfigError` naming ``source``'s ``key`` if given
    (the ``extends`` that named it), else the file. Checked before it is opened."""
    p = Path(path)
    where, field_ = (source, key) if source else (str(p), "")
    named = f"{p}: " if source else ""
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ConfigError(where, field_, f"{named}file not found") from None
    except OSError as exc:
        raise ConfigError(where, field_, f"{named}{exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(where, field_, f"{named}not a regular file")
    if st.st_size > MAX_TOML_BYTES:
        raise ConfigError(
            where, field_, f"{named}{st.st_size} bytes, more than a scenario's {MAX_TOML_BYTES}"
        )
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(where, field_, f"{named}{exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(where, field_, f"{named}not valid TOML: {exc}") from None


#: A file that starts from another: ``extends = "paper.toml"`` (relative to the file,
#: else one of the shipped scenarios by name).
EXTENDS = "extends"
#: Where ``extends`` looks for a name not beside the file: the scenarios shipped.
SHIPPED = Path(__file__).resolve().parent.parent / "scenarios"
#: ... no deeper than this (a loop of files would never end).
MAX_EXTENDS = 8


def _merge(base: dict[str, object], top: dict[str, object]) -> dict[str, object]:
    """``top`` over ``base``: tables merge key by key, anything else (arrays too) replaces."""
    out = dict(base)
    for key, value in top.items():
        old = out.get(key)
        if isinstance(old, dict) and isinstance(value, dict):
            out[key] = _merge(old, value)
        else:
            out[key] = value
    return out


def read_extended(path: str | Path, depth: int = 0, *, named_by: str = "") -> dict[str, object]:
    """Parse a TOML file and, if it has ``extends = "other.toml"``, lay it over that file.

    Tables merge key by key; arrays of tables (``members``, ``faults``) replace
    the base's whole. The chain may be up to :data:`MAX_EXTENDS` files long.
    """
    p = Path(path)
    data = read_toml(p, source=named_by, key=EXTENDS if named_by else "")
    base = data.pop(EXTENDS, None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(str(p), EXTENDS, f"expected a file name, got {_describe(base)}")
    if depth >= MAX_EXTENDS:
        raise ConfigError(str(p), EXTENDS, f"more than {MAX_EXTENDS} files extend each other")
    target = p.parent / base
    if not target.exists() and (SHIPPED / base).exists():
        target = SHIPPED / base  # a shipped scenario by its name, from a file anywhere
    return _merge(read_extended(target, depth + 1, named_by=str(p)), data)


def load_toml(cls: type[T], path: str | Path) -> T:
    """Parse the TOML file at ``path`` (and any file it extends) into the dataclass ``cls``."""
    return _build(cls, read_extended(path), str(path), "")
