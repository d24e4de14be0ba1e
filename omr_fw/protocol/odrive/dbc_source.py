"""The text of ``dbc/odrive-cansimple-<fw>.dbc``: ODrive CAN Simple for nodes 0..63, written here.

Why a generator: the protocol repeats one set of messages for each of the 64 node IDs
(arbitration ID ``node_id << 5 | cmd_id``), so the file is 64 copies of one table; writing that
table once keeps the copies identical, and a test checks the shipped files are this module's
output byte for byte (edit here, then ``python -m omr_fw.protocol.odrive.dbc_source``).

The layout is ODrive's documented one (little-endian, IEEE float32), restricted to the messages
this firmware uses. Firmware 0.5.x (ODrive v3.x) and 0.6.x (ODrive Pro, S1, Micro) differ in the
heartbeat's bytes 5..7 (0.5: motor/encoder/controller error flags; 0.6: the procedure result and
the trajectory-done flag), in the axis error bits, in the signedness of the controller modes
and in Clear_Errors (0.5: no payload; 0.6: one byte, ``Identify``). Cycle times are the drives'
default cyclic rates on 0.5.4 and later (heartbeat 100 ms, encoder estimates 10 ms); on 0.6 they
are what the bring-up sets (``heartbeat_msg_rate_ms``, ``encoder_msg_rate_ms``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

#: Firmware lines this file knows: the ``[motors] odrive_firmware`` choices.
FIRMWARES = ("0.6", "0.5")
#: Node IDs of the 11-bit CAN Simple ID (6 bits).
NODE_IDS = range(64)
#: Bits of the command ID below the node ID.
CMD_BITS = 5


@dataclass(frozen=True)
class Signal:
    """One signal: start bit, length, signed/float, unit, and its value table (code, label)."""

    name: str
    start: int
    length: int
    kind: str = "u"           # "u" unsigned, "s" signed, "f" IEEE float32
    unit: str = ""
    values: tuple[tuple[int, str], ...] = ()


@dataclass(frozen=True)
class Message:
    """One CAN Simple command: its command ID, DLC, sender side, cycle [ms] (0 = on event)."""

    cmd_id: int
    name: str
    length: int
    from_drive: bool
    cycle_ms: int
    signals: tuple[Signal, ...]
    comment: str


AXIS_STATES = ((0, "UNDEFINED"), (1, "IDLE"), (2, "STARTUP_SEQUENCE"),
               (3, "FULL_CALIBRATION_SEQUENCE"), (4, "MOTOR_CALIBRATION"),
               (6, "ENCODER_INDEX_SEARCH"), (7, "ENCODER_OFFSET_CALIBRATION"),
               (8, "CLOSED_LOOP_CONTROL"), (9, "LOCKIN_SPIN"), (10, "ENCODER_DIR_FIND"),
               (11, "HOMING"))
CONTROL_MODES = ((0, "VOLTAGE_CONTROL"), (1, "TORQUE_CONTROL"), (2, "VELOCITY_CONTROL"),
                 (3, "POSITION_CONTROL"))
INPUT_MODES = ((0, "INACTIVE"), (1, "PASSTHROUGH"), (2, "VEL_RAMP"), (3, "POS_FILTER"),
               (4, "MIX_CHANNELS"), (5, "TRAP_TRAJ"), (6, "TORQUE_RAMP"), (7, "MIRROR"),
               (8, "TUNING"))


def messages(firmware: str) -> tuple[Message, ...]:
    """The messages of firmware line ``firmware`` ("0.6" or "0.5"), in command-ID order."""
    if firmware not in FIRMWARES:
        raise ValueError(f"unknown ODrive firmware {firmware!r} (known: {', '.join(FIRMWARES)})")
    old = firmware == "0.5"
    mode_kind = "s" if old else "u"
    if old:
        beat_tail: tuple[Signal, ...] = (
            Signal("Motor_Error_Flag", 40, 1), Signal("Encoder_Error_Flag", 48, 1),
            Signal("Controller_Error_Flag", 56, 1), Signal("Trajectory_Done_Flag", 63, 1))
        clear = _cmd(0x18, "Clear_Errors", 0, (),
                     "Clears the errors of the whole board (both axes), no payload.")
    else:
        beat_tail = (Signal("Procedure_Result", 40, 8), Signal("Trajectory_Done_Flag", 48, 1))
        clear = _cmd(0x18, "Clear_Errors", 1, (Signal("Identify", 0, 8),),
                     "Clears the axis errors; Identify = 1 also blinks the drive's LED.")
    return (
        _reply(0x01, "Heartbeat", 100, (
            Signal("Axis_Error", 0, 32), Signal("Axis_State", 32, 8, values=AXIS_STATES),
            *beat_tail), "Axis error bits and axis state, at heartbeat_rate_ms."),
        _cmd(0x02, "Estop", 0, (),
             "Sets the axis error ESTOP_REQUESTED and disarms; no payload."),
        _cmd(0x07, "Set_Axis_State", 8, (
            Signal("Axis_Requested_State", 0, 32, values=AXIS_STATES),),
            "Requests an axis state: 8 = closed loop, 1 = idle."),
        _reply(0x09, "Get_Encoder_Estimates", 10, (
            Signal("Pos_Estimate", 0, 32, "f", "rev"),
            Signal("Vel_Estimate", 32, 32, "f", "rev/s")),
            "Motor position [turns] and velocity [turns/s], at encoder_rate_ms."),
        _cmd(0x0B, "Set_Controller_Mode", 8, (
            Signal("Control_Mode", 0, 32, mode_kind, values=CONTROL_MODES),
            Signal("Input_Mode", 32, 32, mode_kind, values=INPUT_MODES)),
            "Control mode (2 = velocity) and input mode (1 = passthrough, 2 = ramped)."),
        _cmd(0x0D, "Set_Input_Vel", 8, (
            Signal("Input_Vel", 0, 32, "f", "rev/s"),
            Signal("Input_Torque_FF", 32, 32, "f", "Nm")),
            "Velocity setpoint [turns/s] of the motor and torque feed-forward [Nm]."),
        clear,
    )


def _cmd(cmd_id: int, name: str, length: int, signals: tuple[Signal, ...],
         comment: str) -> Message:
    """A host-to-drive command, sent on event."""
    return Message(cmd_id, name, length, from_drive=False, cycle_ms=0, signals=signals,
                   comment=comment)


def _reply(cmd_id: int, name: str, cycle_ms: int, signals: tuple[Signal, ...],
           comment: str) -> Message:
    """A drive-to-host message of 8 bytes at its default cyclic rate."""
    return Message(cmd_id, name, 8, from_drive=True, cycle_ms=cycle_ms, signals=signals,
                   comment=comment)


def frame_id(node_id: int, cmd_id: int) -> int:
    """The 11-bit arbitration ID of command ``cmd_id`` to or from node ``node_id``."""
    return node_id << CMD_BITS | cmd_id


def message_name(node_id: int, name: str) -> str:
    """The DBC name of message ``name`` of node ``node_id``: ``Node<id>_<name>``."""
    return f"Node{node_id}_{name}"


def _range(sig: Signal) -> str:
    if sig.kind == "f":
        return "[0|0]"
    if sig.kind == "s":
        half = 1 << (sig.length - 1)
        return f"[{-half}|{half - 1}]"
    return f"[0|{(1 << sig.length) - 1}]"


def dbc_text(firmware: str) -> str:
    """The whole DBC of firmware line ``firmware`` for nodes 0..63."""
    msgs = messages(firmware)
    drives = [f"Drive{n}" for n in NODE_IDS]
    out = [f'VERSION "odrive-cansimple-{firmware}"', "", "", "NS_ :", "\tCM_", "\tBA_DEF_",
           "\tBA_", "\tVAL_", "\tBA_DEF_DEF_", "\tSIG_VALTYPE_", "", "BS_:",
           f"BU_: Host {' '.join(drives)}", ""]
    comments: list[str] = []
    attrs: list[str] = []
    vals: list[str] = []
    valtypes: list[str] = []
    for n in NODE_IDS:
        for m in msgs:
            fid = frame_id(n, m.cmd_id)
            sender, receiver = (drives[n], "Host") if m.from_drive else ("Host", drives[n])
            out.append(f"BO_ {fid} {message_name(n, m.name)}: {m.length} {sender}")
            for s in m.signals:
                sign = "-" if s.kind in ("s", "f") else "+"
                out.append(f' SG_ {s.name} : {s.start}|{s.length}@1{sign} (1,0) {_range(s)} '
                           f'"{s.unit}" {receiver}')
                if s.kind == "f":
                    valtypes.append(f"SIG_VALTYPE_ {fid} {s.name} : 1;")
                if s.values:
                    labels = " ".join(f'{code} "{label}"' for code, label in reversed(s.values))
                    vals.append(f"VAL_ {fid} {s.name} {labels} ;")
            out.append("")
            comments.append(f'CM_ BO_ {fid} "{m.comment}";')
            attrs.append(f'BA_ "GenMsgCycleTime" BO_ {fid} {m.cycle_ms};')
    out += comments
    out += ['BA_DEF_  "CanSimpleFirmware" STRING ;',
            'BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;',
            'BA_DEF_DEF_  "CanSimpleFirmware" "";',
            'BA_DEF_DEF_  "GenMsgCycleTime" 0;',
            f'BA_ "CanSimpleFirmware" "{firmware}";']
    out += attrs
    out += vals
    out += valtypes
    return "\n".join(out) + "\n"


def dbc_path(firmware: str, root: Path | None = None) -> Path:
    """Where the DBC of ``firmware`` lives in the source tree (``dbc/`` under ``root``)."""
    base = root if root is not None else Path(__file__).resolve().parents[3]
    return base / "dbc" / f"odrive-cansimple-{firmware}.dbc"


def main(argv: list[str]) -> int:
    """Write both DBCs into ``dbc/`` of the source tree (or of the directory given)."""
    root = Path(argv[0]) if argv else None
    for fw in FIRMWARES:
        path = dbc_path(fw, root)
        path.write_text(dbc_text(fw), encoding="utf-8")
        sys.stdout.write(f"{path}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
