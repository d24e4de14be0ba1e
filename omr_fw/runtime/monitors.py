"""Fault monitors of the running firmware: motors that disobey, slip, a robot off its path.

Freshness (a source that stops) is judged by the loop itself; these monitors catch sources that
keep talking but lie, or a plant that does not follow. All are fed once per tick by the loop
shell and allocate nothing after construction (preallocated lists and rings, ints and floats).

* :class:`MotorMonitor` predicts each wheel's speed from what the firmware commanded, through
  the acceleration limit the motors can deliver (``limits.wheel_accel_limit_rad_s2``; disabled
  motors brake at that limit), and compares it with the measured speed in the feedback frames.
  Measured faster than predicted (or in the other direction) by more than
  ``monitor.runaway_tolerance_rad_s`` for ``monitor.runaway_time_s`` is a **runaway**; slower
  by as much for as long (a jammed wheel, a power stage that does not drive) is **stuck**. The
  prediction ignores the motors' small speed-loop lag on purpose: the tolerance covers it, and a
  model of the lag would be one more thing to get wrong in the monitor that catches wrong models.
  Commands may reach the motors late (a congested gateway): a motor that applies its sets up to
  its command timeout late does what it was told, only late, and past that timeout it stops by
  itself (a MotorFault through its CmdTimeout status). So the band a wheel is judged against
  spans the predictions and commands of the last ``command_delay_s`` (the motors' command
  timeout), not only the current ones: judged against the current prediction alone, a wheel
  50 ms behind a controlled stop's ramp (the command falling at the acceleration limit) plus its
  speed loop's lag is more than the tolerance faster than commanded, a false MotorRunaway.
* :class:`SlipMonitor` compares the robot's displacement seen by two independent sensors over a
  short window: the pose frames, and wheel odometry (the measured wheel speeds through the
  forward kinematics, rotated by the estimated heading, integrated by the trapezoidal rule).
  They disagree when a wheel slips, when a wheel's radius is not the configured one, or when the
  pose source is stuck while the wheels turn; a disagreement above
  ``monitor.slip_tolerance_m_s`` for ``monitor.slip_time_s`` trips it. The monitor cannot tell
  which side is wrong, only that the robot is not where both say it is.
* :class:`PathToleranceMonitor` watches the controller's own tracking error (the estimate
  against the reference row, robot frame): beyond ``monitor.path_tolerance_m`` or
  ``monitor.path_tolerance_deg`` for ``monitor.path_tolerance_time_s`` is a **PathTolerance**
  fault, as ros2's joint_trajectory_controller aborts a goal on its path tolerance. It catches
  what no other monitor sees: tables whose rows drive the robot off the path, a plant the
  controller cannot hold, a start far from the path. It judges the estimate, so it cannot see
  an estimate that is wrong (odometry from a wrongly asserted start pose).

Units: wheel speeds [rad/s] as on the bus (the motor controllers apply gear and direction), so
every tolerance is at the wheel and a gear ratio changes none of them; displacements [m], time in
loop ticks.
"""

from __future__ import annotations

import math

from omr_fw.angles import wrap_angle_rad
from omr_fw.kinematics import MecanumKinematics
from omr_fw.reaction_times import SLIP_WINDOW_S

#: What :meth:`MotorMonitor.check` reports (no allocation: plain ints).
MOTOR_OK = 0
MOTOR_RUNAWAY = 1
MOTOR_STUCK = 2


class MotorMonitor:
    """Runaway and stuck detection from commanded vs measured motor speeds (see module doc)."""

    __slots__ = (
        "_hist_hi",
        "_hist_lo",
        "_hist_newest",
        "_hist_slot",
        "_out_ticks",
        "_rate",
        "_tol",
        "_trip_ticks",
        "predicted_rad_s",
        "tripped_wheel",
        "worst_rad_s",
    )

    def __init__(self, period_s: float, *, wheel_accel_limit_rad_s2: float,
                 tolerance_rad_s: float, time_s: float, command_delay_s: float = 0.0) -> None:
        """``tolerance_rad_s`` at the wheel; ``time_s`` is rounded up to whole ticks.

        ``command_delay_s``: how late a set may be applied without a fault (the motors'
        command timeout) [s]; the band spans that many ticks of history, rounded up.
        """
        step = wheel_accel_limit_rad_s2 * period_s
        self._rate = [step, step, step, step]
        self._tol = tolerance_rad_s
        self._trip_ticks = max(1, math.ceil(time_s / period_s - 1e-9))
        #: Speed each wheel should have now if its motor follows the commands [rad/s].
        self.predicted_rad_s = [0.0, 0.0, 0.0, 0.0]
        self._out_ticks = [0, 0, 0, 0]
        # Per wheel: the smaller and the larger of the prediction and the command of each of
        # the last ceil(delay / Ts) + 1 ticks, the motor at rest before the first; the band is
        # min of the one ring and max of the other. advance writes slot _hist_slot and notes
        # it as the newest.
        depth = max(1, math.ceil(command_delay_s / period_s - 1e-9) + 1)
        self._hist_lo = [[0.0] * depth for _ in range(4)]
        self._hist_hi = [[0.0] * depth for _ in range(4)]
        self._hist_slot = 0
        self._hist_newest = 0
        #: Wheel index (0..3) of the last trip, -1 = none.
        self.tripped_wheel = -1
        #: Largest distance outside the expected band since the last reset [rad/s].
        self.worst_rad_s = 0.0

    def check(self, measured_rad_s: list[float], fresh: bool) -> int:
        """Compare this tick's measured speeds with the expected band; MOTOR_OK/RUNAWAY/STUCK.

        The band of wheel i is [min, max] of its predicted speeds and its commands over the
        command delay (the module docstring), widened by the tolerance: a motor faster than the
        model (an ideal speed loop) is fine while it does not overshoot its command. A wheel
        outside its band for the trip time is judged by where it is then: between the band and
        zero (within the tolerance of zero) it is stuck, beyond the band or on the other side of
        zero it runs away.

        Call before :meth:`advance` of the same tick: the feedback sampled at t_k answers the
        commands sent up to tick k − 1. Stale feedback (``fresh`` False) judges nothing and
        restarts the persistence counts (the loop's freshness check owns that case).

        The newest pair is part of the history, so the band contains it: a speed within the
        tolerance of the newest pair is within the band's (rounding is monotonic), and only a
        speed outside it needs the band itself, the min/max over the history.
        """
        out = self._out_ticks
        if not fresh:
            for i in range(4):
                out[i] = 0
            return MOTOR_OK
        hist_lo = self._hist_lo
        hist_hi = self._hist_hi
        newest = self._hist_newest
        tol = self._tol
        trip = self._trip_ticks
        result = MOTOR_OK
        for i in range(4):
            m = measured_rad_s[i]
            h_lo = hist_lo[i]
            h_hi = hist_hi[i]
            if h_lo[newest] - tol <= m <= h_hi[newest] + tol:
                out[i] = 0                           # inside the band (docstring)
                continue
            lo = min(h_lo)
            hi = max(h_hi)
            if m > hi + tol:
                dev = m - hi
                slower = hi < 0.0 and m < tol        # above a negative band, toward zero
            elif m < lo - tol:
                dev = lo - m
                slower = lo > 0.0 and m > -tol       # below a positive band, toward zero
            else:
                out[i] = 0
                continue
            self.worst_rad_s = max(self.worst_rad_s, dev)
            out[i] += 1
            if out[i] >= trip:
                self.tripped_wheel = i
                if not slower:
                    result = MOTOR_RUNAWAY           # a runaway outranks a stuck wheel
                elif result == MOTOR_OK:
                    result = MOTOR_STUCK
        return result

    def advance(self, cmd_rad_s: list[float], *, enabled: bool) -> None:
        """Move the prediction over one tick toward this tick's command (0 when disabled).

        The pair (prediction, command) replaces the oldest in the history, split into its
        smaller and larger value: the band's min over the one ring and max over the other are
        the min and max over all the pairs' values while they are finite, so that comparisons
        order them totally. The firmware's commands are (the controller returns its clamped
        setpoints or zeros, the ramp scales them down, and the prediction moves toward them
        in finite steps).
        """
        pred = self.predicted_rad_s
        rate = self._rate
        hist_lo = self._hist_lo
        hist_hi = self._hist_hi
        j = self._hist_slot
        self._hist_newest = j
        self._hist_slot = j + 1 if j + 1 < len(hist_lo[0]) else 0
        for i in range(4):
            target = cmd_rad_s[i] if enabled else 0.0
            p = pred[i]
            step = rate[i]
            # The rate limit's comparison also orders the pair: short of the target by more
            # than a step the prediction stays below (above) it, else it reaches it.
            if target > p + step:
                p += step
                new_lo = p
                new_hi = target
            elif target < p - step:
                p -= step
                new_lo = target
                new_hi = p
            else:
                p = new_lo = new_hi = target
            pred[i] = p
            hist_lo[i][j] = new_lo
            hist_hi[i][j] = new_hi

    def reset(self) -> None:
        """Forget persistence counts and the diagnostics (after a host Reset)."""
        for i in range(4):
            self._out_ticks[i] = 0
        self.tripped_wheel = -1
        self.worst_rad_s = 0.0


class SlipMonitor:
    """Pose vs wheel-odometry disagreement over :data:`SLIP_WINDOW_S` (see module doc).

    The disagreement is a speed at the wheels: the translation the two sensors disagree on plus
    the rotation they disagree on times the half diagonal of the wheel rectangle (a bound on the
    disagreement at any wheel), over the window, per second. A slipping wheel shows in both: it
    moves the robot less and turns it.
    """

    __slots__ = ("_body", "_cum_phi", "_cum_x", "_cum_y", "_first_above", "_kin", "_last_om",
                 "_last_vx", "_last_vy", "_lever_m", "_mask", "_n_samples", "_newest_ts",
                 "_next_sample", "_ref_slot", "_ring", "_run", "_s_phi", "_s_tick", "_s_x",
                 "_s_y", "_tick", "_tol", "_trip_ticks", "_ts", "_window_ticks",
                 "disagreement_m_s", "tripped", "worst_m_s")

    def __init__(self, kinematics: MecanumKinematics, period_s: float, *,
                 tolerance_m_s: float, time_s: float, pose_cycle_s: float,
                 max_age_s: float, half_diagonal_m: float) -> None:
        """Size the rings for the window, the pose cycle and the largest pose age.

        ``half_diagonal_m``: from the robot's centre to a wheel, sqrt((L/2)² + (d/2)²).
        """
        self._kin = kinematics
        self._ts = period_s
        self._tol = tolerance_m_s
        self._lever_m = half_diagonal_m
        self._trip_ticks = max(1, math.ceil(time_s / period_s - 1e-9))
        self._window_ticks = max(1, round(SLIP_WINDOW_S / period_s))
        span = 3 * self._window_ticks + math.ceil(max_age_s / period_s) + 4
        size = 1 << max(4, (span - 1).bit_length())
        self._ring = size
        self._mask = size - 1
        # Cumulative odometry displacement at each tick, world frame [m] and heading [rad].
        self._cum_x = [0.0] * size
        self._cum_y = [0.0] * size
        self._cum_phi = [0.0] * size
        self._tick = -1
        self._last_vx = 0.0
        self._last_vy = 0.0
        self._last_om = 0.0
        self._body = [0.0, 0.0, 0.0]
        # Recent pose samples: their sampling tick, position and heading.
        samples = max(4, 3 * math.ceil(SLIP_WINDOW_S / min(pose_cycle_s, period_s)) + 4)
        self._n_samples = samples
        self._s_tick = [-1] * samples
        self._s_x = [0.0] * samples
        self._s_y = [0.0] * samples
        self._s_phi = [0.0] * samples
        self._next_sample = 0
        # The last reference slot found, and the run of in-order samples ending at the newest
        # (length, newest sample tick) that lets _find_ref skip the walk.
        self._ref_slot = -1
        self._run = 0
        self._newest_ts = -1
        self._first_above = -1
        #: Latest disagreement [m/s] (-1 = not judged yet), and the largest since reset.
        self.disagreement_m_s = -1.0
        self.worst_m_s = 0.0
        #: The disagreement has stayed above the tolerance for the trip time (not latched: the
        #: state machine latches the fault).
        self.tripped = False

    def on_tick(self, wheel_rad_s: list[float], phi_rad: float, tick: int) -> None:
        """Integrate one tick of odometry in the world frame (call every tick, before poses)."""
        body = self._body
        self._kin.forward_into(wheel_rad_s, body)
        self.on_tick_body(body, phi_rad, tick)

    def on_tick_body(self, body: list[float], phi_rad: float, tick: int) -> None:
        """:meth:`on_tick` from the body velocity of these speeds, already solved elsewhere."""
        c = math.cos(phi_rad)
        s = math.sin(phi_rad)
        b0 = body[0]
        b1 = body[1]
        vx = c * b0 - s * b1
        vy = s * b0 + c * b1
        om = body[2]
        mask = self._mask
        prev = self._tick
        cum_x = self._cum_x
        cum_y = self._cum_y
        cum_phi = self._cum_phi
        if prev < 0 or tick - prev >= self._ring:
            x = y = phi = 0.0
            self.restart()
        else:
            # Trapezoid over every tick since the last call (a skipped tick is an overrun).
            h = 0.5 * self._ts
            j = prev & mask
            x = cum_x[j]
            y = cum_y[j]
            phi = cum_phi[j]
            dx = h * (self._last_vx + vx)
            dy = h * (self._last_vy + vy)
            dphi = h * (self._last_om + om)
            for t in range(prev + 1, tick + 1):
                x += dx
                y += dy
                phi += dphi
                j = t & mask
                cum_x[j] = x
                cum_y[j] = y
                cum_phi[j] = phi
        j = tick & mask
        cum_x[j] = x
        cum_y[j] = y
        cum_phi[j] = phi
        self._last_vx = vx
        self._last_vy = vy
        self._last_om = om
        self._tick = tick

    def on_pose(self, x_m: float, y_m: float, phi_rad: float, age_s: float, tick: int) -> None:
        """An accepted pose sample this tick, taken ``age_s`` ago; judge the window."""
        back = round(age_s / self._ts)
        ts = tick - back if back > 0 else tick
        if self._tick < 0 or tick - ts >= self._ring - 3 * self._window_ticks - 2:
            return
        n = self._n_samples
        ref = self._find_ref(ts)
        self._ref_slot = ref
        i = self._next_sample
        self._s_tick[i] = ts
        self._s_x[i] = x_m
        self._s_y[i] = y_m
        self._s_phi[i] = phi_rad
        self._next_sample = i + 1 if i + 1 < n else 0
        if ts < 0:
            self._run = 0
        elif ts >= self._newest_ts:
            self._run += 1
        else:
            self._run = 1
        self._newest_ts = ts
        if ref < 0:
            return
        r_tick = self._s_tick[ref]
        dt_ticks = ts - r_tick
        if dt_ticks > 3 * self._window_ticks or self._tick - r_tick >= self._ring:
            self._first_above = -1       # a gap in the samples: judge the next window afresh
            self.tripped = False
            return
        mask = self._mask
        a = r_tick & mask
        b = ts & mask
        cum_x = self._cum_x
        cum_y = self._cum_y
        cum_phi = self._cum_phi
        ex = (x_m - self._s_x[ref]) - (cum_x[b] - cum_x[a])
        ey = (y_m - self._s_y[ref]) - (cum_y[b] - cum_y[a])
        dphi = wrap_angle_rad(phi_rad - self._s_phi[ref])
        ephi = dphi - (cum_phi[b] - cum_phi[a])
        d = (math.hypot(ex, ey) + abs(ephi) * self._lever_m) / (dt_ticks * self._ts)
        self.disagreement_m_s = d
        if d > self.worst_m_s:  # noqa: PLR1730  (max(worst, d) keeps worst unless d > worst)
            self.worst_m_s = d
        first = self._first_above
        if d <= self._tol:
            first = -1
        elif first < 0:
            first = tick
        self._first_above = first
        self.tripped = first >= 0 and tick - first >= self._trip_ticks

    def _scan_ref(self, ts: int) -> int:
        """Slot of the newest stored sample at least one window older than ``ts`` (-1: none).

        The definition: walk from the newest sample back (never to the slot the next sample
        overwrites); a slot never written or a sample newer than ``ts`` ends the walk empty.
        """
        n = self._n_samples
        j = self._next_sample
        s_tick = self._s_tick
        old_enough = ts - self._window_ticks
        for _ in range(n - 1):
            j = j - 1 if j > 0 else n - 1
            st = s_tick[j]
            if st <= old_enough:
                return j if st >= 0 else -1
            if st > ts or st < 0:
                return -1
        return -1

    def _find_ref(self, ts: int) -> int:
        """:meth:`_scan_ref`, in O(1) while the samples come in time order (the usual case).

        When the previous reference and every newer sample are one run of non-decreasing,
        non-negative sample ticks and ``ts`` continues it, the walk back would stop in that run
        at its last sample <= ts - window, which lies at or after the previous reference: walk
        forward from there instead. Anything else takes the full walk. A property test checks
        both give the same slot on random streams, out-of-order samples included.
        """
        ref = self._ref_slot
        n = self._n_samples
        nxt_free = self._next_sample
        newest = nxt_free - 1 if nxt_free > 0 else n - 1
        if ref < 0 or ref == nxt_free or ts < self._newest_ts \
                or (newest - ref) % n >= self._run:
            return self._scan_ref(ts)
        s_tick = self._s_tick
        old_enough = ts - self._window_ticks
        j = ref + 1 if ref + 1 < n else 0
        while j != nxt_free and s_tick[j] <= old_enough:
            ref = j
            j = j + 1 if j + 1 < n else 0
        return ref

    def restart(self) -> None:
        """Forget the pose samples and the persistence (a gap; odometry keeps integrating)."""
        for i in range(self._n_samples):
            self._s_tick[i] = -1
        self._next_sample = 0
        self._ref_slot = -1
        self._run = 0
        self._newest_ts = -1
        self._first_above = -1
        self.tripped = False

    def reset(self) -> None:
        """Clear the diagnostics too (after a host Reset)."""
        self.restart()
        self.disagreement_m_s = -1.0
        self.worst_m_s = 0.0


class PathToleranceMonitor:
    """Tracking error beyond a bound for a time (see the module docstring); not latched."""

    __slots__ = ("_over_ticks", "_tol_m", "_tol_rad", "_trip_ticks", "tripped", "worst_m",
                 "worst_rad")

    def __init__(self, period_s: float, *, tolerance_m: float, tolerance_rad: float,
                 time_s: float) -> None:
        """Bounds on |(e_xr, e_yr)| [m] and |e_φ| [rad]; ``time_s`` rounded up to ticks."""
        self._tol_m = tolerance_m
        self._tol_rad = tolerance_rad
        self._trip_ticks = max(1, math.ceil(time_s / period_s - 1e-9))
        self._over_ticks = 0
        #: The error has been beyond a bound for the trip time.
        self.tripped = False
        #: Largest position [m] and heading [rad] error seen while running, since reset.
        self.worst_m = 0.0
        self.worst_rad = 0.0

    def update(self, e_xr_m: float, e_yr_m: float, e_phi_rad: float) -> bool:
        """One running tick's controller error; returns :attr:`tripped`."""
        pos = math.hypot(e_xr_m, e_yr_m)
        head = abs(e_phi_rad)
        # max(worst, x) keeps worst unless x > worst: the same comparison, without the call
        # (builtin max parses its arguments, keywords included, on every call).
        if pos > self.worst_m:  # noqa: PLR1730
            self.worst_m = pos
        if head > self.worst_rad:  # noqa: PLR1730
            self.worst_rad = head
        if pos > self._tol_m or head > self._tol_rad:
            self._over_ticks += 1
        else:
            self._over_ticks = 0
        self.tripped = self._over_ticks >= self._trip_ticks
        return self.tripped

    def idle(self) -> None:
        """A tick that is not running: the persistence starts afresh."""
        self._over_ticks = 0
        self.tripped = False

    def reset(self) -> None:
        """Forget the persistence and the diagnostics (after a host Reset)."""
        self.idle()
        self.worst_m = 0.0
        self.worst_rad = 0.0
