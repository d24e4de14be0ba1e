"""Per-tick cost of the cia402 PDOs: ``canopen``'s PdoMap objects against the link's packers.

Why: the issue leaves the per-tick path to ``canopen`` if its PDO objects are fast enough. One
tick of four generic drives is four RPDO1 (controlword, target velocity) built and four TPDO1
(statusword, velocity actual) taken in. ``canopen`` side: a RemoteNode per drive with RPDO1 and
TPDO1 mapped in code, ``map[name].raw = value`` for the two RPDO values and the map's ``data``
read (what ``transmit`` sends, without a bus), and ``on_message`` of the TPDO map with the two
values read back by ``.raw``. Link side: :meth:`Cia402MotorLink.setpoint_frames` (which also
steps the controlword and converts units) and four :meth:`Cia402MotorLink.accept`. Each figure
is the best of several passes (noise only adds time).

    python bench/cia402_pdo.py
"""

from __future__ import annotations

import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import canopen
from canopen import objectdictionary as od

from omr_fw.protocol.cia402.motors import Cia402MotorLink

NODES = (1, 2, 3, 4)
TICKS = 2000
PASSES = 5


def _var(name: str, index: int, sub: int, data_type: int) -> Any:
    v = od.ODVariable(name, index, sub)
    v.data_type = data_type
    v.access_type = "rw"
    return v


def _record(name: str, index: int, members: list[tuple[str, int, int]]) -> Any:
    rec = od.ODRecord(name, index)
    for mname, sub, dt in members:
        rec.add_member(_var(mname, index, sub, dt))
    return rec


def _dictionary() -> Any:
    d = canopen.ObjectDictionary()  # type: ignore[no-untyped-call]
    for name, index, dt in (("Controlword", 0x6040, od.UNSIGNED16),
                            ("Target velocity", 0x60FF, od.INTEGER32),
                            ("Statusword", 0x6041, od.UNSIGNED16),
                            ("Velocity actual", 0x606C, od.INTEGER32)):
        d.add_object(_var(name, index, 0, dt))
    for comm, mapping in ((0x1400, 0x1600), (0x1800, 0x1A00)):
        d.add_object(_record(f"comm {comm:04X}", comm, [("COB-ID", 1, od.UNSIGNED32),
                                                        ("Transmission type", 2, od.UNSIGNED8)]))
        d.add_object(_record(f"map {mapping:04X}", mapping,
                             [("Count", 0, od.UNSIGNED8)] + [(f"Object {i}", i, od.UNSIGNED32)
                                                             for i in range(1, 9)]))
    return d


def _canopen_tick() -> Callable[[int], None]:
    network = canopen.Network()
    rpdos, tpdos = [], []
    for n in NODES:
        node = network.add_node(n, _dictionary())
        r = node.rpdo[1]
        r.clear()
        r.add_variable(0x6040)
        r.add_variable(0x60FF)
        t = node.tpdo[1]
        t.clear()
        t.add_variable(0x6041)
        t.add_variable(0x606C)
        rpdos.append((r["Controlword"], r["Target velocity"], r))
        tpdos.append((t["Statusword"], t["Velocity actual"], t))
    feedback = struct.pack("<Hi", 0x0237, 1234)

    def tick(k: int) -> None:
        for cw, vel, m in rpdos:
            cw.raw = 0x0F
            vel.raw = k
            bytes(m.data)
        for sw, va, m in tpdos:
            m.on_message(0x181, feedback, 0.0)
            sw.raw  # noqa: B018 (the read is the cost measured)
            va.raw  # noqa: B018
    return tick


def _link_tick() -> Callable[[int], None]:
    link = Cia402MotorLink(node_ids=NODES, profiles=("generic",) * 4, gear_ratios=[1.0] * 4,
                           directions=[1] * 4, period_s=0.01)
    link.arm_frames()
    feedback = struct.pack("<Hi", 0x0237, 1234)
    ids = tuple(0x180 + n for n in NODES)
    w = [1.0, 2.0, 3.0, 4.0]

    def tick(k: int) -> None:
        link.setpoint_frames(w)
        for fid in ids:
            link.accept(fid, feedback, k)
    return tick


def best_us_per_tick(tick: Callable[[int], None]) -> float:
    best = float("inf")
    for _ in range(PASSES):
        t0 = time.perf_counter()
        for k in range(TICKS):
            tick(k)
        best = min(best, (time.perf_counter() - t0) / TICKS)
    return best * 1e6


def main() -> None:
    c = best_us_per_tick(_canopen_tick())
    o = best_us_per_tick(_link_tick())
    print(f"canopen PdoMap: {c:.1f} us/tick; cia402 link: {o:.1f} us/tick; ratio {c / o:.1f}")


if __name__ == "__main__":
    main()
