"""Typed TOML sections: frozen dataclasses whose fields carry unit, meaning and bounds.

Why a schema and not ``dict.get``: every key a user writes is checked once, at load, with the file
and the key in the message (unknown keys, wrong types, non-finite numbers, out-of-range values),
and the same metadata prints the documented configuration (``omr-fw config show``).

Field metadata keys: ``unit`` (str), ``doc`` (str), ``gt`` / ``ge`` / ``le`` (float bounds),
``choices`` (tuple of allowed strings), ``safe_le`` (a safety bound, see below).

Two kinds of upper bound. ``le`` is what the firmware can represent or compute with at all; no
configuration goes beyond it. ``safe_le`` bounds a monitor's timeout, count or tolerance: a value
beyond it switches the monitor off in effect (a pose timeout of 1e300 s never trips), so it is
refused unless the configuration lifts that key's bound by name, in one place: the ``[unsafe]``
table's ``allow`` list (:data:`UNSAFE_SECTION`), passed to :func:`build_section` as ``unsafe``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from omr_fw.errors import ConfigError
from omr_fw.files import TEXT_FILE_CAP_BYTES, read_regular_file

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
    safe_le: float | None = None,
) -> Any:
    """A dataclass field with its unit, meaning and bounds (see the module docstring)."""
    meta: dict[str, Any] = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "le": le,
                            "choices": choices, "safe_le": safe_le}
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
        try:
            number = float(value)
        except OverflowError:
            raise ConfigError(f"expected a finite number, got an integer of "
                              f"{len(str(abs(value)))} digits", where) from None
        if not math.isfinite(number):
            raise ConfigError(f"expected a finite number, got {value!r}", where)
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"expected a string, got {value!r}", where)
        return value
    raise TypeError(f"unsupported field type {tp}")


#: The table whose ``allow`` list names the keys whose safety bound (``safe_le``) is lifted.
UNSAFE_SECTION = "unsafe"


def _check_bounds(value: Any, meta: Mapping[str, Any], where: str, *,
                  unsafe_ok: bool = False) -> None:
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
            raise ConfigError(f"must be at most {le}, got {_show(value)}", where)
        safe = meta.get("safe_le")
        if safe is not None and not unsafe_ok and not value <= safe:
            key = where.rpartition(": ")[2].split("[")[0]
            raise ConfigError(f"must be at most {safe:g}, its safety bound, got {_show(value)}"
                              f"{lift_hint(key)}", where)


def lift_hint(key: str) -> str:
    """How a message says to lift ``key``'s safety bound (the one way: ``[unsafe] allow``)."""
    return (f" (to go beyond it, name the key in the configuration's [{UNSAFE_SECTION}] "
            f"allow = [\"{key}\"])")


def _show(value: float) -> str:
    """A number for a message: an integer of hundreds of digits by its size only."""
    if isinstance(value, int) and abs(value) >= 10**15:
        return f"an integer of {len(str(abs(value)))} digits"
    return f"{value}"


def build_section(cls: type[T], data: Any, source: str, prefix: str = "",
                  base: T | None = None, *, unsafe: frozenset[str] = frozenset()) -> T:
    """Build dataclass ``cls`` from a TOML table, rejecting unknown keys and bad values.

    ``source`` names the origin (a file path, ``defaults``); ``prefix`` is the dotted key of this
    table. Messages name the place as ``SOURCE: dotted.key``. Nested dataclass fields are built
    recursively from sub-tables, starting from the parent's default for that table (wheel 3's
    defaults are wheel 3's, not a generic wheel's); ``base`` is that default. ``unsafe``
    holds the dotted keys whose safety bound (``safe_le``) is lifted.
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
                                           None if default is dataclasses.MISSING else default,
                                           unsafe=unsafe)
            continue
        key_where = f"{source}: {key}"
        value = _coerce(data[f.name], tp, key_where)
        _check_bounds(value, f.metadata, key_where, unsafe_ok=key in unsafe)
        if isinstance(value, tuple):
            _check_items(value, f.metadata, key_where, key in unsafe)
        kwargs[f.name] = value
    try:
        if base is not None:
            return typing.cast(T, dataclasses.replace(typing.cast(Any, base), **kwargs))
        return cls(**kwargs)
    except ConfigError as exc:
        if exc.where is None:
            raise ConfigError(exc.what, here) from None
        raise


def _check_items(value: tuple[Any, ...], meta: Mapping[str, Any], where: str,
                 unsafe_ok: bool) -> None:
    for i, item in enumerate(value):
        if isinstance(item, tuple):
            _check_items(item, meta, f"{where}[{i}]", unsafe_ok)
        elif isinstance(item, (int, float)):
            _check_bounds(item, meta, f"{where}[{i}]", unsafe_ok=unsafe_ok)


def safety_bounds(cls: type[Any], prefix: str = "") -> dict[str, float]:
    """Every dotted key of the dataclass tree ``cls`` that has a safety bound, with the bound."""
    out: dict[str, float] = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out.update(safety_bounds(typing.cast(type[Any], tp), key))
        elif f.metadata.get("safe_le") is not None:
            out[key] = float(f.metadata["safe_le"])
    return out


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
    except (RecursionError, ValueError):
        raise ConfigError(f"the value of {key.strip()} is not usable (nested too deeply or an "
                          f"integer too long)", where) from None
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
    """Read a TOML file, turning every failure into a :class:`ConfigError` naming the file.

    The file must be a regular file of at most :data:`~omr_fw.files.TEXT_FILE_CAP_BYTES`
    (:func:`~omr_fw.files.read_regular_file`).
    """
    data = read_regular_file(path, TEXT_FILE_CAP_BYTES, ConfigError, "a TOML file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("not valid TOML (not UTF-8 text)", path) from None
    return parse_toml(text, path)


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """Parse TOML text; every failure is a :class:`ConfigError` at ``where``.

    tomllib recurses once per nesting level and converts integers with ``int()``: arrays
    nested thousands deep raise RecursionError, an integer of more than 4300 digits ValueError.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML ({exc})", where) from None
    except RecursionError:
        raise ConfigError("not usable TOML (arrays or tables nested too deeply)", where) \
            from None
    except ValueError:
        raise ConfigError("not usable TOML (an integer of more digits than Python converts, "
                          "4300)", where) from None


def to_toml(obj: Any, resolved: Mapping[str, str] | None = None,
            shown: Mapping[str, Callable[[Any], str]] | None = None) -> str:
    """Render a config dataclass tree as commented TOML (``# [unit] meaning`` after each key).

    ``resolved`` maps dotted keys left at automatic (``None``) to a text describing the value
    actually in force, so ``config show`` prints what the firmware will use; ``shown`` maps
    dotted keys whose file form differs from their value in memory to the TOML they print.
    """
    lines: list[str] = []
    _emit(obj, "", lines, resolved or {}, shown or {})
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


def _emit(obj: Any, prefix: str, lines: list[str], resolved: Mapping[str, str],
          shown_as: Mapping[str, Callable[[Any], str]]) -> None:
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
        safe = f.metadata.get("safe_le")
        bound = f"(safety bound {safe:g}: [{UNSAFE_SECTION}] allow lifts it)" if safe is not None \
            else ""
        comment = " ".join(p for p in (f"[{unit}]" if unit else "", doc, bound) if p)
        if value is None:
            shown = resolved.get(key, "automatic")
            scalars.append(f"# {f.name} = (automatic: {shown})" + (f"  # {comment}" if comment
                                                                     else ""))
        else:
            text = shown_as[key](value) if key in shown_as else _fmt_value(value)
            scalars.append(f"{f.name} = {text}" + (f"  # {comment}" if comment else ""))
    if scalars:
        if prefix:
            lines.append(f"\n[{prefix}]")
        lines.extend(scalars)
    for name, value in tables:
        _emit(value, f"{prefix}.{name}" if prefix else name, lines, resolved, shown_as)
