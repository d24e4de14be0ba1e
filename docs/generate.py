"""Write the generated parts of the reference pages from their sources of truth.

The lists a user looks things up in (configuration keys, frames and signals, faults, plant knobs)
are facts that already live in code and in the DBC. Copying them by hand into Markdown is how
documentation drifts, so each such list sits in its page between two markers::

    <!-- generated: NAME (python docs/generate.py) -->
    ...
    <!-- end generated: NAME -->

and this script rewrites what lies between them. ``python docs/generate.py`` updates the pages;
``python docs/generate.py --check`` changes nothing and exits 1 naming every stale block, which is
what ``tests/repo/test_docs.py`` runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
if str(ROOT) not in sys.path:    # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

_BLOCK = re.compile(
    r"(<!-- generated: (?P<name>[a-z0-9-]+) \(python docs/generate\.py\) -->\n)"
    r"(?P<body>.*?)"
    r"(<!-- end generated: (?P=name) -->)", re.DOTALL)


def _cell(text: Any) -> str:
    """A Markdown table cell: no line breaks, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _type_text(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        return f"{_type_text(members[0])} or automatic"
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_type_text(args[0])}"
        return "array [" + ", ".join(_type_text(a) for a in args) + "]"
    return {float: "number", int: "integer", bool: "boolean", str: "string"}.get(tp, str(tp))


def _value_text(value: Any) -> str:
    if value is None:
        return "automatic"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        if len(value) > 4:
            return f"({len(value)} values)"
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    if dataclasses.is_dataclass(value):
        return "(table)"
    return str(value)


def _bounds_text(meta: typing.Mapping[str, Any]) -> str:
    parts = []
    if meta.get("choices"):
        parts.append(" / ".join(str(c) for c in meta["choices"]))
    if meta.get("gt") is not None:
        parts.append(f"> {meta['gt']:g}")
    if meta.get("ge") is not None:
        parts.append(f"≥ {meta['ge']:g}")
    if meta.get("le") is not None:
        parts.append(f"≤ {meta['le']:g}")
    return ", ".join(parts)


def config_keys() -> str:
    """Every configuration key, section by section, from the config dataclasses."""
    from omr_fw.config import Config

    hints_cache: dict[type, dict[str, Any]] = {}
    lines: list[str] = []

    def emit(cls: type, obj: Any, prefix: str) -> None:
        hints = hints_cache.setdefault(cls, typing.get_type_hints(cls))
        rows = []
        nested = []
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                nested.append((f.name, value))
                continue
            meta = f.metadata
            rows.append(f"| `{f.name}` | {_cell(_type_text(hints[f.name]))} | "
                        f"{_cell(_value_text(value))} | {_cell(meta.get('unit', ''))} | "
                        f"{_cell(_bounds_text(meta))} | {_cell(meta.get('doc', ''))} |")
        if rows:
            lines.extend([f"### `[{prefix}]`", "", (cls.__doc__ or "").strip().split("\n")[0],
                          "", "| key | type | default | unit | allowed | meaning |",
                          "|---|---|---|---|---|---|", *rows, ""])
        for name, value in nested:
            emit(type(value), value, f"{prefix}.{name}" if prefix else name)

    cfg = Config()
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        emit(type(value), value, f.name)
    return "\n".join(lines)


def dbc_messages() -> str:
    """The frames of the shipped DBC with every signal, from the DBC itself (cantools)."""
    from omr_fw.protocol.dbc import load_dbc

    db = load_dbc()
    out = ["| ID | message | sender → receivers | cycle | bytes |", "|---|---|---|---|---|"]
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        receivers = sorted({r for s in m.signals for r in s.receivers})
        cycle = f"{m.cycle_time} ms" if m.cycle_time else "event"
        out.append(f"| 0x{m.frame_id:03X} | {m.name} | {', '.join(m.senders)} → "
                   f"{', '.join(receivers)} | {cycle} | {m.length} |")
    out.append("")
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        out.extend([f"#### 0x{m.frame_id:03X} {m.name}", "", _cell(m.comment or ""), "",
                    "| signal | bits | scale | unit | range | meaning |",
                    "|---|---|---|---|---|---|"])
        for s in sorted(m.signals, key=lambda s: s.start):
            sign = "signed" if s.is_signed else "unsigned"
            span = "" if s.minimum is None else f"{s.minimum:g} … {s.maximum:g}"
            meaning = s.comment or ""
            if s.choices:
                meaning += " Values: " + ", ".join(f"{int(k)} = {v}"
                                                   for k, v in sorted(s.choices.items()))
            out.append(f"| {s.name} | {s.start}+{s.length} {sign} | {s.scale:g} | "
                       f"{_cell(s.unit or '')} | {span} | {_cell(meaning)} |")
        out.append("")
    return "\n".join(out)


def fault_catalogue() -> str:
    """Every injectable fault of ``omr-fw sim --inject``, from the emulator's catalogue."""
    from hil import faults

    out = []
    for spec in faults.CATALOGUE.values():
        params = ", ".join(
            f"`{p.name}` = {_value_text(p.default)}{(' ' + p.unit) if p.unit else ''} "
            f"({_cell(p.doc)})" for p in spec.params) or "none"
        out.extend([f"#### `{spec.name}` ({spec.where})", "", f"- what: {_cell(spec.summary)}",
                    (f"- parameters besides `at` and `for` (default {spec.default_for_s:g} s): "
                     f"{params}"),
                    f"- expected reaction: {_cell(spec.reaction)}"])
        if spec.reaction_odrive:
            out.append(f"- on the ODrive backend: {_cell(spec.reaction_odrive)}")
        if spec.reaction_cia402:
            out.append(f"- on the CiA 402 backend: {_cell(spec.reaction_cia402)}")
        if len(spec.protocols) == 1:
            out.append(f"- applies to `[motors] protocol = \"{spec.protocols[0]}\"` only "
                       f"(default `at` = {spec.default_at_s:g} s)")
        else:
            names = ", ".join(f'`"{p}"`' for p in spec.protocols)
            out.append(f"- applies to `[motors] protocol` = {names}")
        out.append("")
    return "\n".join(out)


def plant_knobs() -> str:
    """Every ``[plant]`` knob of the emulator with its values in both named plants."""
    from hil.plant_config import knobs

    out = ["| key | unit | default | ideal | meaning |", "|---|---|---|---|---|"]
    out.extend(f"| `{k.key}` | {_cell(k.unit)} | {_cell(k.default)} | {_cell(k.ideal)} | "
               f"{_cell(k.meaning)} |" for k in knobs())
    return "\n".join(out)


GENERATORS: dict[str, Callable[[], str]] = {
    "config-keys": config_keys,
    "dbc-messages": dbc_messages,
    "fault-catalogue": fault_catalogue,
    "plant-knobs": plant_knobs,
}


def render(text: str, where: str) -> str:
    """``text`` with every generated block rewritten; ValueError for an unknown block name."""
    def one(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in GENERATORS:
            raise ValueError(f"{where}: unknown generated block {name!r}")
        return f"{m.group(1)}{GENERATORS[name]().rstrip()}\n{m.group(4)}"
    return _BLOCK.sub(one, text)


def pages() -> list[Path]:
    """The Markdown pages under docs/."""
    return sorted(DOCS.glob("*.md"))


def stale_pages() -> list[str]:
    """Pages whose generated blocks differ from what their sources give now."""
    return [p.name for p in pages()
            if render(p.read_text(encoding="utf-8"), p.name) != p.read_text(encoding="utf-8")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="change nothing; exit 1 naming every page whose lists are stale")
    args = parser.parse_args(argv)
    if args.check:
        stale = stale_pages()
        for name in stale:
            print(f"docs/{name} is stale: run python docs/generate.py", file=sys.stderr)
        return 1 if stale else 0
    for p in pages():
        old = p.read_text(encoding="utf-8")
        new = render(old, p.name)
        if new != old:
            p.write_text(new, encoding="utf-8")
            print(f"wrote docs/{p.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
