"""The CiA 402 plant on the other side of the SIL's bus: emulated drives on the robot's wheels.

The lockstep contract is :mod:`hil.emulator`'s, as the ODrive plant's
(:mod:`hil.odrive.emulator`): :meth:`Cia402Emulator.run_until` integrates the shared plant
(:class:`hil.plant.Plant`) and publishes the pose frames due up to ``t_ns``, each at its due
time, then advances the drives (state machine, heartbeat consumer and producer) to ``t_ns``;
:meth:`Cia402Emulator.receive` drains the bus and acts on every frame now (RPDOs, SYNC, NMT,
SDO). Each emulated axis drives one plant wheel (:class:`hil.cia402.drive.Wheel`): the speed
loop is the plant's wheel drive (its lag, speed and acceleration limits), the velocity and
position actual are that wheel's, sampled at the SYNC.

The drives are set up as the firmware's configuration expects them (node IDs, profiles, units
from ``[motors] cia402_*`` and the wheels' gear ratios and directions): a user configures a real
drive's node ID and velocity unit once with its own tool. Everything else the firmware writes
by SDO in :meth:`Cia402Emulator.start_up`, before the first tick, on a listener thread
(:meth:`hil.cia402.emulator.Cia402Drives.serving`): those frames are counted apart
(:attr:`Cia402Emulator.start_up_frames`) and not in the lockstep's accounting.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import can

from hil.cia402.axis import ENABLED, FAULT, FAULT_REACTION
from hil.cia402.drive import DriveSpec, EmulatedDrive, Wheel
from hil.cia402.emulator import Cia402Drives
from hil.controllers import MotorStatus
from hil.emulator import EmulatorStats
from hil.noise import streams
from hil.plant import Plant
from hil.plant_config import PlantConfig
from hil.plant_hooks import PlantFaultHooks
from hil.pose_source import PoseSource
from hil.robot import offset_pose
from omr_fw.config import Config
from omr_fw.protocol.dbc import load_dbc

#: Velocity units per motor r/min of the generic drives' named units (the drive's setting).
_UNITS_PER_RPM = {"rpm": 1.0, "0.1rpm": 10.0}
#: Encoder counts per motor turn of the emulated drives (position actual 0x6064).
COUNTS_PER_REV = 4096
_RAD_S_PER_RPM = 2.0 * math.pi / 60.0
NS_PER_S = 1_000_000_000


def drive_layout(cfg: Config) -> tuple[list[DriveSpec], list[tuple[int, int]]]:
    """The drives ``cfg`` expects and, per wheel, its (node ID, axis index).

    A two-axis (zlac8015d) node's first wheel listed is its left axis (sub-index 1).
    """
    m = cfg.motors
    specs: list[DriveSpec] = []
    where: list[tuple[int, int]] = []
    for i, (n, profile) in enumerate(zip(m.cia402_node_ids, m.cia402_profiles, strict=True)):
        where.append((n, m.cia402_node_ids[:i].count(n)))
        if n in (s.node_id for s in specs):
            continue
        zlac = profile == "zlac8015d"
        specs.append(DriveSpec(n, axes=2 if zlac else 1,
                               actual_per_target=10.0 if zlac else 1.0,
                               counts_per_unit_s=COUNTS_PER_REV / 60.0))
    return specs, where


def target_units_per_rpm(cfg: Config, wheel: int) -> float:
    """Target velocity units per motor r/min of wheel ``wheel``'s drive (0-based)."""
    m = cfg.motors
    if m.cia402_profiles[wheel] == "zlac8015d":
        return 1.0
    unit = m.cia402_velocity_unit
    return m.cia402_units_per_rpm if unit == "user" else _UNITS_PER_RPM[unit]


class Cia402Emulator(PlantFaultHooks):
    """CiA 402 drives on the four wheels and the robot in simulated time."""

    def __init__(self, cfg: Config, plant: PlantConfig, bus: can.BusABC, *,
                 initial_pose: tuple[float, float, float], seed: int = 0,
                 db: Any = None) -> None:
        self.cfg = cfg
        self.bus = bus
        self.db = db if db is not None else load_dbc()
        start = offset_pose(initial_pose, plant.start_offset_x_m, plant.start_offset_y_m,
                            math.radians(plant.start_offset_deg))
        self._plant = Plant(cfg, plant, start)
        specs, where = drive_layout(cfg)
        self.drives = Cia402Drives(bus, specs)
        #: Per wheel: the emulated drive and the axis index on it.
        self.wheel_axes: tuple[tuple[EmulatedDrive, int], ...] = tuple(
            (self.drives.by_node[n], a) for n, a in where)
        for i, ((drive, axis), wd, w) in enumerate(zip(self.wheel_axes, self._plant.drives,
                                                       cfg.wheels.as_tuple(), strict=True)):
            per_rad_s = target_units_per_rpm(cfg, i) / _RAD_S_PER_RPM * w.gear_ratio * \
                w.direction
            drive.bind(axis, Wheel(wd, per_rad_s,
                                   COUNTS_PER_REV / (2.0 * math.pi) * w.gear_ratio * w.direction,
                                   wd.accel_limit_rad_s2))
        # The own emulator's two children, the pose stream second: one seed gives every
        # backend the same pose noise, so their tracking is compared on one realisation.
        _speed_noise, pose_noise = streams(seed, 2)
        self._pose = PoseSource(self.db, plant, pose_noise)
        pose = self._pose
        self._pose_msgs = (
            can.Message(arbitration_id=pose.codec_a.frame_id, is_extended_id=False,
                        data=pose.data_a),
            can.Message(arbitration_id=pose.codec_b.frame_id, is_extended_id=False,
                        data=pose.data_b))
        self._pose_due_ns = 0
        #: Frames sent and received during :meth:`start_up` (the SDO configuration).
        self.start_up_frames = (0, 0)

    # -- start-up and lockstep --------------------------------------------------------------

    def start_up(self, configure: Callable[[], None]) -> None:
        """Power the drives on, then run the master's blocking SDO start-up ``configure()``.

        What the drives sent until it returned (their boot-up messages included) and what they
        took is :attr:`start_up_frames`.
        """
        self.drives.boot()
        with self.drives.serving():
            configure()
        got = self.drives.settle()
        self.start_up_frames = (self.drives.frames_sent, self.drives.served + got)

    @property
    def t_ns(self) -> int:
        """Simulated time [ns]."""
        return self._plant.t_ns

    def run_until(self, t_ns: int) -> None:
        """Integrate to ``t_ns`` (pose frames at their due times), then advance the drives."""
        plant = self._plant
        if t_ns < plant.t_ns:
            raise ValueError(f"time runs forward: {t_ns} ns is before {plant.t_ns} ns")
        pose = self._pose
        while True:
            t_event = min(pose.next_sample_ns, self._pose_due_ns)
            if t_event > t_ns:
                break
            plant.advance_to(t_event)
            while pose.next_sample_ns <= t_event:
                pose.take_sample(plant.x_m, plant.y_m, plant.phi_rad)
            if self._pose_due_ns == t_event:
                pose.update()
                for msg in self._pose_msgs:
                    msg.timestamp = t_event / NS_PER_S
                    self.drives.send(msg)
                self._pose_due_ns += pose.cycle_ns
        plant.advance_to(t_ns)
        self.drives.run_until(t_ns)

    def receive(self) -> None:
        """Drain the bus and act on every frame now."""
        self.drives.receive()

    # -- plant views and counters -------------------------------------------------------------

    @property
    def frames_received(self) -> int:
        """Frames taken from the bus in the lockstep."""
        return self.drives.frames_received

    @property
    def heartbeat_losses(self) -> int:
        """The firmware's heartbeat lost, reacted to, summed over the drives."""
        return sum(d.heartbeat_losses for d in self.drives.drives)

    @property
    def watchdog_trips(self) -> int:
        """The drives' command timeout is their heartbeat consumer: its expiries."""
        return self.heartbeat_losses

    #: No two-frame sets and no length check counted apart: nothing rejected or dropped.
    rejected_total = 0
    halves_dropped = 0

    @property
    def stats(self) -> EmulatorStats:
        """The counters in the own emulator's shape (the SIL report reads either)."""
        drives = self.drives
        ds = drives.drives
        return EmulatorStats(
            frames_sent=drives.frames_sent - self.start_up_frames[0],
            frames_sent_by_message=dict(drives.sent_by_id_name()),
            send_errors=drives.send_errors, cmd_frames_received=drives.frames_received,
            cmd_frames_accepted=drives.frames_received, rejected={},
            sets_applied=sum(d.rpdos_applied for d in ds), sets_ignored_disabled=0,
            halves_dropped=0, timeouts=self.heartbeat_losses, enables=0, disables=0,
            faults_cleared=0, other_frames=0, fd_frames=0)

    @property
    def enabled(self) -> bool:
        """Whether every axis is in operation enabled."""
        return all(d.axes[a].state == ENABLED for d, a in self.wheel_axes)

    @property
    def setpoints_rad_s(self) -> tuple[float, float, float, float]:
        """The wheel speed targets in force [rad/s at the wheel] (after the speed limit)."""
        d = self._plant.drives
        return (d[0].target_rad_s, d[1].target_rad_s, d[2].target_rad_s, d[3].target_rad_s)

    @property
    def motor_status(self) -> tuple[MotorStatus, MotorStatus, MotorStatus, MotorStatus]:
        """Each axis in the own protocol's words: a heartbeat-loss fault CmdTimeout."""
        def status(d: EmulatedDrive, a: int) -> MotorStatus:
            ax = d.axes[a]
            if ax.state in (FAULT, FAULT_REACTION):
                return MotorStatus.CMD_TIMEOUT if ax.fault_code == 0x8130 else MotorStatus.FAULT
            return MotorStatus.ENABLED if ax.state == ENABLED else MotorStatus.DISABLED
        s = [status(d, a) for d, a in self.wheel_axes]
        return (s[0], s[1], s[2], s[3])

    def _axis_of(self, wheel: int) -> tuple[EmulatedDrive, int]:
        if wheel not in (1, 2, 3, 4):
            raise ValueError(f"wheels are 1..4, got {wheel}")
        return self.wheel_axes[wheel - 1]

    def refuse_enable(self, wheel: int, refuse: bool) -> None:
        """Wheel ``wheel``'s axis stays in switch on disabled from now on (or no longer)."""
        drive, axis = self._axis_of(wheel)
        drive.axes[axis].refusing = refuse

    def drive_fault(self, wheel: int, code: int) -> None:
        """Wheel ``wheel``'s axis faults now: fault reaction, EMCY with error ``code``."""
        drive, axis = self._axis_of(wheel)
        drive.inject_fault(axis, code)

    def mute_heartbeat(self, wheel: int, muted: bool) -> None:
        """Wheel ``wheel``'s drive stops (or resumes) sending its heartbeat."""
        self._axis_of(wheel)[0].heartbeat_muted = muted

    def reset_drive(self, wheel: int) -> None:
        """Wheel ``wheel``'s drive resets now: boot-up message, pre-operational, defaults."""
        self._axis_of(wheel)[0].boot()
