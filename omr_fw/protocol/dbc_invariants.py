"""What the firmware relies on in any DBC, the shipped one or one named in ``[bus] dbc``.

A DBC that loads strictly can still break the firmware silently: W1_SpeedCmd and W2_SpeedCmd
swapped (the robot turns the wrong wheels), two messages with one frame ID or one E2E data ID
(a frame of one is taken for the other), or a cycle time of 65 s (a feedback timeout of minutes).
:func:`dbc_problems` lists every such problem; :func:`check_dbc` refuses the first.

The checks:

* **Frame IDs**: unique, 11-bit, classic (no FD); 8-byte frames as the codec packs them.
* **E2E data IDs**: 16 per message and unique across all messages, so that a valid frame of one
  message never passes the CRC of another.
* **Cycle times**: HostCommand event-driven (0); every other message cyclic within
  [:data:`MIN_CYCLE_MS`, :data:`MAX_CYCLE_MS`], the sources the firmware watches (pose, wheel
  feedback) within :data:`MAX_SOURCE_CYCLE_MS`; the halves of a set, and the four wheel feedback
  frames, share one cycle time.
* **Layout**: every message of the shipped DBC exists under its name with the same length, and
  every one of its signals with the same start bit, length, byte order, signedness and unit.
  Scale, offset and range may differ (the codec reads them from the DBC); extra messages (other
  nodes on a shared bus) are allowed, under the same ID and data-ID rules.
"""

from __future__ import annotations

from typing import Any

from omr_fw.errors import OmrError, ProtocolError
from omr_fw.protocol.e2e import data_ids_of

#: Shortest cycle time of a cyclic message [ms].
MIN_CYCLE_MS = 1
#: Longest cycle time of a cyclic message the firmware sends or reads [ms]: FwStatus and
#: MotorEnable repeat at most this far apart.
MAX_CYCLE_MS = 1000
#: Longest cycle time of the pose and wheel-feedback frames [ms]: their timeouts derive from it,
#: and a 100 Hz loop fed less often than this is not tracking.
MAX_SOURCE_CYCLE_MS = 100
#: Event-driven messages (GenMsgCycleTime 0).
EVENT_MESSAGES = ("HostCommand",)
#: Messages whose cycle times the firmware turns into timeouts.
SOURCE_MESSAGES = ("PoseA", "PoseB", "WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4")
#: Groups that must share one cycle time.
SAME_CYCLE = (("PoseA", "PoseB"), ("MotorCmdA", "MotorCmdB"),
              ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4"))
#: Largest standard (11-bit) identifier.
MAX_STANDARD_ID = 0x7FF


def dbc_problems(db: Any, reference: Any) -> list[str]:
    """Every broken invariant of ``db`` (``reference``: the shipped DBC), one sentence each."""
    return [*_id_problems(db), *_data_id_problems(db), *_cycle_problems(db),
            *_layout_problems(db, reference)]


def check_dbc(db: Any, reference: Any, where: str) -> None:
    """Raise :class:`ProtocolError` naming the first broken invariant and the file."""
    problems = dbc_problems(db, reference)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ProtocolError(problems[0] + more, where)


def _id_problems(db: Any) -> list[str]:
    out = []
    seen: dict[int, str] = {}
    for msg in db.messages:
        fid = msg.frame_id
        if fid in seen:
            out.append(f"frame ID 0x{fid:03X} is used by both {seen[fid]} and {msg.name}")
        seen.setdefault(fid, msg.name)
        if msg.is_extended_frame or fid > MAX_STANDARD_ID:
            out.append(f"{msg.name}: frame ID 0x{fid:X} is not an 11-bit identifier")
        if getattr(msg, "is_fd", False):
            out.append(f"{msg.name}: a CAN FD frame on a classic-CAN protocol")
    return out


def _data_id_problems(db: Any) -> list[str]:
    out = []
    owner: dict[int, str] = {}
    for msg in db.messages:
        try:
            ids = data_ids_of(msg)
        except OmrError as exc:
            out.append(f"{msg.name}: {exc.what}")
            continue
        for data_id in ids:
            if data_id in owner:
                out.append(f"E2E data ID {data_id} is used by both {owner[data_id]} and "
                           f"{msg.name}")
            owner.setdefault(data_id, msg.name)
    return out


def _cycle_problems(db: Any) -> list[str]:
    out = []
    by_name = {m.name: m for m in db.messages}
    for msg in db.messages:
        ms = int(msg.cycle_time or 0)
        if msg.name in EVENT_MESSAGES:
            if ms:
                out.append(f"{msg.name} is event-driven, but its GenMsgCycleTime is {ms} ms")
            continue
        top = MAX_SOURCE_CYCLE_MS if msg.name in SOURCE_MESSAGES else MAX_CYCLE_MS
        if not MIN_CYCLE_MS <= ms <= top:
            out.append(f"{msg.name}: GenMsgCycleTime {ms} ms is outside "
                       f"{MIN_CYCLE_MS}..{top} ms")
    for group in SAME_CYCLE:
        cycles = {n: int(by_name[n].cycle_time or 0) for n in group if n in by_name}
        if len(set(cycles.values())) > 1:
            shown = ", ".join(f"{n} {c} ms" for n, c in cycles.items())
            out.append(f"{', '.join(group)} must share one GenMsgCycleTime, got {shown}")
    return out


def _signal_layout(sig: Any) -> tuple[int, int, str, bool, str]:
    return (sig.start, sig.length, sig.byte_order, bool(sig.is_signed), sig.unit or "")


def _layout_problems(db: Any, reference: Any) -> list[str]:
    out = []
    mine = {m.name: m for m in db.messages}
    for ref in reference.messages:
        msg = mine.get(ref.name)
        if msg is None:
            out.append(f"no message {ref.name}")
            continue
        if msg.length != ref.length:
            out.append(f"{ref.name}: {msg.length} bytes, the firmware packs {ref.length}")
        signals = {s.name: s for s in msg.signals}
        for rs in ref.signals:
            s = signals.get(rs.name)
            if s is None:
                out.append(f"{ref.name}: no signal {rs.name}")
            elif _signal_layout(s) != _signal_layout(rs):
                start, length, order, signed, unit = _signal_layout(rs)
                out.append(f"{ref.name}.{rs.name} is at bit {s.start}, {s.length} bits, "
                           f"{s.byte_order}, {'signed' if s.is_signed else 'unsigned'}, "
                           f"{s.unit or 'no unit'}; the firmware expects bit {start}, "
                           f"{length} bits, {order}, {'signed' if signed else 'unsigned'}, "
                           f"{unit or 'no unit'}")
        out.extend(f"{ref.name}: signal {name} is not in the shipped protocol"
                   for name in sorted(signals.keys() - {s.name for s in ref.signals}))
    return out
