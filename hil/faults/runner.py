"""Switching injections on and off on the simulated clock."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from hil.emulator import NS_PER_S
from hil.faults.effects import Effect, Env, make_effect
from hil.faults.parse import Injection


@dataclass
class _Item:
    inj: Injection
    effect: Effect
    t0_ns: int
    t1_ns: int
    active: bool = False


class FaultRunner:
    """Switches injections on and off on the simulated clock and asks them what to do.

    Injections are numbered in the order they were given (or :meth:`add`-ed); a soak that adds
    one after another forgets the finished ones (:meth:`forget`), so nothing grows with the run.
    """

    def __init__(self, injections: Sequence[Injection], env: Env) -> None:
        """Every injection's effect is built now (parameters checked), switched on later."""
        self.env = env
        self.fault_bus = env.fault_bus
        self.node = env.node
        self._items: dict[int, _Item] = {}
        self._next_id = 0
        #: Called with an injection's number just before it is switched on (the SIL takes the
        #: counters an effect may change at once, such as a drive's watchdog expiry).
        self.on_start: Callable[[int], None] | None = None
        for inj in injections:
            self.add(inj)

    def add(self, inj: Injection) -> int:
        """Schedule one more injection; returns its number."""
        effect = make_effect(inj, self.env, self._next_id)
        if effect.node and self.node is None:
            raise ValueError(f"{inj.name} needs the SIL's third node")
        t0 = round(inj.at_s * NS_PER_S)
        t1 = t0 + max(round(inj.for_s * NS_PER_S), self.env.period_ns)
        i = self._next_id
        self._items[i] = _Item(inj, effect, t0, t1)
        self._next_id += 1
        return i

    def forget(self, i: int) -> None:
        """Drop a finished injection (switching it off first if it is still on)."""
        item = self._items.pop(i, None)
        if item is not None and item.active:
            self._detach(item.effect)
            item.effect.stop()

    @property
    def injections(self) -> list[Injection]:
        """The injections still known, by number."""
        return [self._items[i].inj for i in sorted(self._items)]

    def injection(self, i: int) -> Injection:
        """Injection number ``i``."""
        return self._items[i].inj

    @property
    def end_ns(self) -> int:
        """When the last injection ends (0 without any)."""
        return max((item.t1_ns for item in self._items.values()), default=0)

    def begin_tick(self, tick: int, t_ns: int) -> list[int]:
        """Switch injections for tick ``tick``; returns the numbers switched on now."""
        started: list[int] = []
        for i, item in self._items.items():
            on = item.t0_ns <= t_ns < item.t1_ns
            if on == item.active:
                continue
            item.active = on
            if on:
                started.append(i)
                if self.on_start is not None:
                    self.on_start(i)
                self._attach(item.effect)
                item.effect.start()
            else:
                self._detach(item.effect)
                item.effect.stop()
        self.fault_bus.begin_tick(tick, t_ns)
        return started

    def _attach(self, e: Effect) -> None:
        if e.rx:
            self.fault_bus.rx_effects.append(e)
        if e.tx:
            self.fault_bus.tx_effects.append(e)
        if e.node and self.node is not None:
            self.node.effects.append(e)

    def _detach(self, e: Effect) -> None:
        for group in (self.fault_bus.rx_effects, self.fault_bus.tx_effects,
                      self.node.effects if self.node is not None else []):
            if e in group:
                group.remove(e)

    def skip_ticks(self) -> int:
        """Firmware ticks to skip after the one just run (the longest active overrun)."""
        n = 0
        for item in self._items.values():
            if item.active:
                n = max(n, item.effect.skip_ticks())
        return n

    def end_tick(self) -> None:
        """After the firmware's tick: released frames, then the node's turn."""
        self.fault_bus.end_tick()
        if self.node is not None:
            self.node.step()
