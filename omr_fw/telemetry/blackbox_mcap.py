"""The black box as MCAP (``--blackbox FILE.mcap``): the same rows as the CSV, for Foxglove.

Each row of the ring becomes the firmware's pose, wheels, controller errors and state on the
topics of a recording (:mod:`omr_fw.telemetry.recording`), stamped with loop time (tick ×
period, the time base of the dump's file name), plus the whole row on ``/blackbox/row`` with
the CSV's column names. The file is the one :meth:`omr_fw.runtime.blackbox.BlackBox.dump`
created (never a link, never over a file): the SDK writes into that open file.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, BinaryIO

from omr_fw.runtime import blackbox as bb
from omr_fw.runtime.states import Fault, State
from omr_fw.telemetry.recording import (
    ERRORS_SCHEMA,
    TOPIC_ERRORS,
    TOPIC_POSE,
    TOPIC_STATE,
    TOPIC_WHEELS,
    WHEELS_SCHEMA,
    foxglove_sdk,
    json_channel,
    pose_in_frame,
)

#: The whole black-box row, by CSV column name.
TOPIC_ROW = "/blackbox/row"

_NUMBER = {"type": "number"}
_NAME = {"type": "string"}
_ROW_SCHEMA = {"type": "object", "properties": dict.fromkeys(bb.FIELDS, _NUMBER),
               "required": list(bb.FIELDS)}
#: The black box has no start refusal: its state topic has the recording's fields but that.
_STATE_SCHEMA = {"type": "object", "required": ["tick", "row", "state", "fault"],
                 "properties": {"tick": _NUMBER, "row": _NUMBER, "state": _NAME,
                                "fault": _NAME}}


def _name(enum: Any, value: float) -> str:
    try:
        return str(enum(int(value)).name)
    except ValueError:
        return str(int(value))


def write_rows(fh: BinaryIO, rows: Sequence[Sequence[float]], period_ns: int) -> None:
    """Write ``rows`` (:data:`bb.FIELDS` order, oldest first) as MCAP to the open file ``fh``."""
    fg = foxglove_sdk("--blackbox")
    ctx = fg.Context()
    writer = fg.open_mcap(fh, context=ctx)
    try:
        pose = fg.channels.PoseInFrameChannel(TOPIC_POSE, context=ctx)
        wheels = json_channel(fg, TOPIC_WHEELS, "omr.Wheels", WHEELS_SCHEMA, ctx)
        errors = json_channel(fg, TOPIC_ERRORS, "omr.ControllerErrors", ERRORS_SCHEMA, ctx)
        state = json_channel(fg, TOPIC_STATE, "omr.BlackBoxState", _STATE_SCHEMA, ctx)
        whole = json_channel(fg, TOPIC_ROW, "omr.BlackBoxRow", _ROW_SCHEMA, ctx)
        for row in rows:
            k = int(row[bb.TICK])
            t_ns = max(0, k) * period_ns
            r = int(row[bb.ROW])
            pose.log(pose_in_frame(fg.messages, t_ns, row[bb.X_M], row[bb.Y_M],
                                   row[bb.PHI_RAD]), log_time=t_ns)
            wheels.log({"tick": k,
                        "setpoint_rad_s": [row[bb.CMD_W1], row[bb.CMD_W2], row[bb.CMD_W3],
                                           row[bb.CMD_W4]],
                        "feedback_rad_s": [row[bb.FB_W1], row[bb.FB_W2], row[bb.FB_W3],
                                           row[bb.FB_W4]]}, log_time=t_ns)
            errors.log({"tick": k, "row": r, "e_xr_m": row[bb.E_XR_M],
                        "e_yr_m": row[bb.E_YR_M], "e_phi_rad": row[bb.E_PHI_RAD]},
                       log_time=t_ns)
            state.log({"tick": k, "row": r, "state": _name(State, row[bb.STATE]),
                       "fault": _name(Fault, row[bb.FAULT])}, log_time=t_ns)
            whole.log(dict(zip(bb.FIELDS, row, strict=True)), log_time=t_ns)
    finally:
        writer.close()
