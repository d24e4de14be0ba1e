"""Typed TOML sections: frozen dataclasses whose fields carry unit, meaning and bounds.

Why a schema and not ``dict.get``: every key a user writes is checked once, at load, with the file
and the key in the message (unknown keys, wrong types, non-finite numbers, out-of-range values),
and the same metadata prints the documented configuration (``omr-fw config show``).

Field metadata keys: ``unit`` (str), ``doc`` (str), ``gt`` / ``ge`` / ``le`` (float bounds),
``choices`` (tuple of allowed strings).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from omr_fw.errors import ConfigError

T = TypeVar("T")


def spec(
    default: Any,
    unit: str = "",
    doc: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with its unit, meaning and bounds (see the module docstring)."""
    meta: dict[str, Any] = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "le": le,
                            "choices": choices}
    if isinstance(default, (list, dict)):
        raise TypeError("mutable defaults are not allowed: use tuples")
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    return str(tp)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and return it in canonical form."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(members) != 1:
            raise TypeError(f"unsupported union {tp}")
        return _coerce(value, members[0], where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"expected an array, got {type(value).__name__}", where)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"expected an array of {len(args)} values, got {len(value)}", where)
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(
            zip(value, args, strict=True)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"expected true or false, got {value!r}", where)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"expected an integer, got {value!r}", where)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"expected a number, got {value!r}", where)
        if not math.isfinite(value):
            raise ConfigError(f"expected a finite number, got {value!r}", where)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", where)
        return value
    raise TypeError(f"unsupported field type {tp}")


def _check_bounds(value: Any, meta: Mapping[str, Any], where: str) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"must be one of {', '.join(choices)}, got {value!r}", where)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        gt, ge, le = meta.get("gt"), meta.get("ge"), meta.get("le")
        if gt is not None and not value > gt:
            raise ConfigError(f"must be greater than {gt}, got {value}", where)
        if ge is not None and not value >= ge:
            raise ConfigError(f"must be at least {ge}, got {value}", where)
        if le is not None and not value <= le:
            raise ConfigError(f"must be at most {le}, got {value}", where)


def build_section(cls: type[T], data: Any, source: str, prefix: str = "",
                  base: T | None = None) -> T:
    """Build dataclass ``cls`` from a TOML table, rejecting unknown keys and bad values.

    ``source`` names the origin (a file path, ``defaults``); ``prefix`` is the dotted key of this
    table. Messages name the place as ``SOURCE: dotted.key``. Nested dataclass fields are built
    recursively from sub-tables, starting from the parent's default for that table (wheel 3's
    defaults are wheel 3's, not a generic wheel's); ``base`` is that default.
    """
    here = f"{source}: {prefix}" if prefix else source
    if not isinstance(data, Mapping):
        raise ConfigError(f"expected a table, got {type(data).__name__}", here)
    assert dataclasses.is_dataclass(cls)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(
            f"unknown key {unknown[0]!r} (known keys here: {', '.join(sorted(names))})",
            f"{source}: {key}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            default = getattr(base, f.name) if base is not None else f.default
            kwargs[f.name] = build_section(typing.cast(type[Any], tp), data[f.name], source, key,
                                           None if default is dataclasses.MISSING else default)
            continue
        key_where = f"{source}: {key}"
        value = _coerce(data[f.name], tp, key_where)
        _check_bounds(value, f.metadata, key_where)
        if isinstance(value, tuple):
            _check_items(value, f.metadata, key_where)
        kwargs[f.name] = value
    try:
        if base is not None:
            return typing.cast(T, dataclasses.replace(typing.cast(Any, base), **kwargs))
        return cls(**kwargs)
    except ConfigError as exc:
        if exc.where is None:
            raise ConfigError(exc.what, here) from None
        raise


def _check_items(value: tuple[Any, ...], meta: Mapping[str, Any], where: str) -> None:
    for i, item in enumerate(value):
        if isinstance(item, tuple):
            _check_items(item, meta, f"{where}[{i}]")
        elif isinstance(item, (int, float)):
            _check_bounds(item, meta, f"{where}[{i}]")


def parse_override(text: str, where: str = "--set") -> tuple[list[str], Any]:
    """Parse ``SECTION.KEY=VALUE``: the value is read as TOML, else taken as a bare string."""
    if "=" not in text:
        raise ConfigError(f"expected SECTION.KEY=VALUE, got {text!r}", where)
    key, _, raw = text.partition("=")
    path = [p.strip() for p in key.strip().split(".")]
    if len(path) < 2 or not all(path):
        raise ConfigError(f"expected SECTION.KEY=VALUE, got {text!r}", where)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_overrides(raw: dict[str, Any], overrides: list[str], skip_first: str | None = None
                    ) -> dict[str, Any]:
    """Return a copy of ``raw`` with ``SECTION.KEY=VALUE`` overrides applied.

    Overrides whose first path element is ``skip_first`` (e.g. ``plant``) are left out: another
    schema owns them.
    """
    out: dict[str, Any] = _deep_copy(raw)
    for text in overrides:
        path, value = parse_override(text)
        if skip_first is not None and path[0] == skip_first:
            continue
        node = out
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{part!r} is not a table", f"--set {text}")
            node = child
        node[path[-1]] = value
    return out


def _deep_copy(d: dict[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in d.items()}


def load_toml(path: str) -> dict[str, Any]:
    """Read a TOML file, turning every failure into a :class:`ConfigError` naming the file."""
    try:
        with Path(path).open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("file not found", path) from None
    except IsADirectoryError:
        raise ConfigError("is a directory, expected a TOML file", path) from None
    except PermissionError:
        raise ConfigError("permission denied", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML ({exc})", path) from None
    except UnicodeDecodeError:
        raise ConfigError("not valid TOML (not UTF-8 text)", path) from None


def to_toml(obj: Any, resolved: Mapping[str, str] | None = None) -> str:
    """Render a config dataclass tree as commented TOML (``# [unit] meaning`` after each key).

    ``resolved`` maps dotted keys left at automatic (``None``) to a text describing the value
    actually in force, so ``config show`` prints what the firmware will use.
    """
    lines: list[str] = []
    _emit(obj, "", lines, resolved or {})
    return "\n".join(lines).strip() + "\n"


def _fmt_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_fmt_value(v) for v in value) + "]"
    return str(value)


def _emit(obj: Any, prefix: str, lines: list[str], resolved: Mapping[str, str]) -> None:
    scalars: list[str] = []
    tables: list[tuple[str, Any]] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            tables.append((f.name, value))
            continue
        key = f"{prefix}.{f.name}" if prefix else f.name
        unit = f.metadata.get("unit", "")
        doc = f.metadata.get("doc", "")
        comment = " ".join(p for p in (f"[{unit}]" if unit else "", doc) if p)
        if value is None:
            shown = resolved.get(key, "automatic")
            scalars.append(f"# {f.name} = (automatic: {shown})" + (f"  # {comment}" if comment
                                                                     else ""))
        else:
            scalars.append(f"{f.name} = {_fmt_value(value)}" + (f"  # {comment}" if comment
                                                               else ""))
    if scalars:
        if prefix:
            lines.append(f"\n[{prefix}]")
        lines.extend(scalars)
    for name, value in tables:
        _emit(value, f"{prefix}.{name}" if prefix else name, lines, resolved)
