"""``--inject NAME[:at=S,for=S,KEY=VALUE,...]``: one injection, parsed and checked."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hil.faults.catalogue import (
    CATALOGUE,
    FLAG,
    MAX_FAULT_TIME_S,
    FaultSpec,
    Param,
    format_value,
)
from omr_fw.errors import UsageError


@dataclass(frozen=True)
class Injection:
    """One ``--inject`` item: a fault, when, for how long, with which parameters."""

    spec: FaultSpec
    at_s: float
    for_s: float
    params: Mapping[str, Any]
    text: str

    @property
    def name(self) -> str:
        """The fault's name."""
        return self.spec.name

    @property
    def until_s(self) -> float:
        """When it ends [s of simulated time]."""
        return self.at_s + self.for_s

    def canonical(self) -> str:
        """``NAME:at=..,for=..,k=v`` with every parameter, defaults included."""
        items = [f"at={self.at_s:g}", f"for={self.for_s:g}"]
        items += [f"{k}={format_value(v)}" for k, v in self.params.items()]
        return f"{self.name}:{','.join(items)}"


def parse_injection(text: str, flag: str = FLAG) -> Injection:
    """Parse ``NAME[:at=S,for=S,KEY=VALUE,...]``; UsageError naming the flag and the bad part."""
    where = f"{flag} {text}"
    name, _, rest = text.strip().partition(":")
    spec = CATALOGUE.get(name.strip())
    if spec is None:
        raise UsageError(f"unknown fault {name.strip()!r} (known: {', '.join(CATALOGUE)}; "
                         f"omr-fw sim --list-faults describes them)", where)
    at_s = spec.default_at_s
    for_s = spec.default_for_s
    values: dict[str, Any] = {p.name: p.default for p in spec.params}
    by_name = {p.name: p for p in spec.params}
    seen: set[str] = set()
    for item in (rest.split(",") if rest.strip() else []):
        key, eq, raw = item.partition("=")
        key, raw = key.strip(), raw.strip()
        if not eq or not key or not raw:
            raise UsageError(f"expected KEY=VALUE, got {item.strip()!r}", where)
        if key in seen:
            raise UsageError(f"{key} given twice", where)
        seen.add(key)
        if key in ("at", "for"):
            value = Param(key, 0.0, "s", "", lo=0.0, hi=MAX_FAULT_TIME_S).parse(raw, where)
            if key == "at":
                at_s = float(value)
            else:
                for_s = float(value)
        elif key in by_name:
            values[key] = by_name[key].parse(raw, where)
        else:
            known = ", ".join(["at", "for", *by_name])
            raise UsageError(f"{spec.name} has no parameter {key!r} (it takes {known})", where)
    return Injection(spec=spec, at_s=at_s, for_s=for_s, params=values, text=text)


def check_within(injections: Sequence[Injection], end_s: float, what: str,
                 flag: str = FLAG) -> None:
    """Refuse an injection that ends after ``end_s``, the end of the mission's run [s].

    The run goes on until the last injection has ended (so that its effect is seen), so an
    ``at`` of 1e9 s would simulate 1e9 s of standstill: bounded by the mission instead.
    ``what`` says how ``end_s`` is made up, for the message.
    """
    for inj in injections:
        if inj.at_s + inj.for_s > end_s:
            raise UsageError(f"at + for = {inj.at_s + inj.for_s:g} s is after the end of the "
                             f"run at {end_s:g} s ({what})", f"{flag} {inj.text}")
