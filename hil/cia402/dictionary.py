"""The object dictionary of an emulated drive, built in code for ``canopen``'s LocalNode.

The communication objects a master configures (heartbeat consumer 0x1016 and producer 0x1017,
error behaviour 0x1029, four RPDOs 0x1400/0x1600 and four TPDOs 0x1800/0x1A00 on their default
COB-IDs) and the CiA 402 objects of profile velocity mode. A two-axis drive (``axes`` 2, the
ZLAC8015D layout) has the per-axis objects as arrays (sub-index 1 left, 2 right), a 32-bit
statusword holding both axes and the vendor communication-loss timeout 0x2000.
"""

from __future__ import annotations

from typing import Any

#: CiA 301 data type codes (the object dictionary's DATATYPE entries).
I8, I16, I32, U8, U16, U32 = 0x2, 0x3, 0x4, 0x5, 0x6, 0x7


def _od() -> Any:
    """``canopen``'s object dictionary module, imported when a drive is built.

    ``canopen`` is the cia402 extra: the emulator's other modules (the SIL, the fault catalogue)
    import this package's classes without it.
    """
    from canopen import objectdictionary  # noqa: PLC0415 (the optional extra)

    return objectdictionary


def _var(name: str, index: int, sub: int, data_type: int, *, default: int = 0,
         access: str = "rw") -> Any:
    v = _od().ODVariable(name, index, sub)
    v.data_type = data_type
    v.access_type = access
    v.default = default
    return v


def _array(name: str, index: int, data_type: int, count: int, *, record: bool = False,
           sub0: int | None = None) -> Any:
    """Sub 0 the count (read-only; ``sub0`` given: that default, writable), subs 1..count."""
    od = _od()
    arr = (od.ODRecord if record else od.ODArray)(name, index)
    arr.add_member(_var(f"{name} count", index, 0, U8, default=count if sub0 is None else sub0,
                        access="ro" if sub0 is None else "rw"))
    for i in range(1, count + 1):
        arr.add_member(_var(f"{name} {i}", index, i, data_type))
    return arr


def build_dictionary(node_id: int, axes: int) -> Any:
    """The dictionary of a drive at ``node_id`` with ``axes`` axes (1 or 2)."""
    od = _od()
    d = od.ObjectDictionary()
    d.add_object(_var("Device type", 0x1000, 0, U32, default=0x00020192, access="ro"))
    d.add_object(_var("Error register", 0x1001, 0, U8, default=0, access="ro"))
    d.add_object(_array("Consumer heartbeat time", 0x1016, U32, 1))
    d.add_object(_var("Producer heartbeat time", 0x1017, 0, U16, default=0))
    d.add_object(_array("Error behaviour", 0x1029, U8, 1))
    for i in range(4):
        for comm, mapping, base, ttype in ((0x1400, 0x1600, 0x200, 255),
                                           (0x1800, 0x1A00, 0x180, 255)):
            rec = od.ODRecord(f"PDO comm {comm + i:04X}", comm + i)
            rec.add_member(_var("Highest sub-index", comm + i, 0, U8, default=2, access="ro"))
            rec.add_member(_var("COB-ID", comm + i, 1, U32, default=base + 0x100 * i + node_id))
            rec.add_member(_var("Transmission type", comm + i, 2, U8, default=ttype))
            d.add_object(rec)
            d.add_object(_array(f"PDO map {mapping + i:04X}", mapping + i, U32, 8,
                                record=True, sub0=0))
    d.add_object(_var("Abort connection option code", 0x6007, 0, I16, default=1))
    d.add_object(_var("Error code", 0x603F, 0, U16, default=0, access="ro"))
    d.add_object(_var("Controlword", 0x6040, 0, U16, default=0))
    d.add_object(_var("Statusword", 0x6041, 0, U32 if axes == 2 else U16, default=0, access="ro"))
    d.add_object(_var("Modes of operation", 0x6060, 0, I8, default=0))
    d.add_object(_var("Modes of operation display", 0x6061, 0, I8, default=0, access="ro"))
    for name, index, dt in (("Velocity actual", 0x606C, I32), ("Position actual", 0x6064, I32),
                            ("Target velocity", 0x60FF, I32),
                            ("Profile acceleration", 0x6083, U32),
                            ("Profile deceleration", 0x6084, U32)):
        d.add_object(_var(name, index, 0, dt) if axes == 1 else _array(name, index, dt, 2))
    if axes == 2:
        d.add_object(_var("Communication-loss timeout", 0x2000, 0, U16, default=0))
    return d
