"""The firmware's one read port: what ``run``, ``sim``, the soak and the benches may read.

:meth:`omr_fw.runtime.firmware.Firmware.status` returns a :class:`FirmwareStatus` after a tick:
an immutable snapshot, so a caller cannot change the firmware through it and need not know which
part (state machine, inbox, estimator, monitors) keeps which figure. Taking one builds a small
tuple and a copy of the rejection counts: callers take it between ticks, never inside one.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from omr_fw.runtime.states import Fault, Refusal, State


class FirmwareStatus(NamedTuple):
    """One snapshot of the firmware after its last tick (see the module docstring)."""

    #: Loop tick of the last tick run (-1 before the first).
    tick: int
    state: State
    fault: Fault
    #: Why the last Start was refused (``Refusal.NONE`` when it was not).
    refusal: Refusal
    #: Table row of the last running tick (-1 before the first).
    row: int
    #: Rows of the tables (the mission's length in ticks).
    n_rows: int
    #: Wheel-speed setpoints sent in the last tick, wheels 1..4 [rad/s].
    cmd_rad_s: tuple[float, float, float, float]
    #: Estimated pose [m, m, rad].
    x_m: float
    y_m: float
    phi_rad: float
    #: Whether the last enable frame asked for enabled motors.
    enable_sent: bool
    #: Whether some motor controller reports a fault of its own (the motor link's judgement).
    motors_faulted: bool
    #: Ticks the loop skipped because it ran late (the one overrun count; sent in FwTelemetry).
    overruns: int
    frames_tx: int
    send_errors: int
    frames_accepted: int
    frames_rejected: int
    #: Rejected frames by reason (the inbox's counters, copied).
    rejected_by_reason: dict[str, int]
    #: E2E-valid frames on this firmware's own IDs that another node sent.
    own_id_frames: int
    #: Ticks whose drain ended at the frame bound with frames still queued.
    backlog_ticks: int
    pose_jumps_rejected: int
    pose_ages_rejected: int
    host_rate_limited: int
    #: Worst distances beyond the monitors' bands since their last reset.
    motor_worst_rad_s: float
    slip_worst_m_s: float
    path_worst_m: float
    path_worst_rad: float
    #: The last black-box file written (None: none yet) and why the last dump failed ("").
    blackbox_written: Path | None
    blackbox_error: str
    #: Under a MotorFault: which controllers reported what when it latched ("" otherwise).
    motor_fault_detail: str = ""
    #: Under a MotorsNotEnabled refusal: why the motors were not enabled when the arming
    #: timeout ran out ("" otherwise).
    not_enabled_detail: str = ""
