"""``motors test``: one wheel slowly for a moment, then a verdict on its configuration.

After the shared start (:mod:`omr_fw.bringup.arming`) the wheel is commanded ``speed_rad_s``
for ``duration_s``, the other three zero, then zero until it stands (at most
:data:`COAST_S`); the driver disarms after. The second half of the spin is the measuring
window (the speed has settled by then at a slow speed):

* **Follows.** The mean measured speed has the command's sign and is within
  :data:`SPEED_TOLERANCE` of it; otherwise the controller turns against its setpoint, or does not
  reach it (its own speed limit, scaling or load).
* **Mounting.** Where the link's encoder counts the motor shaft independently of its speed
  (``counts_check_mounting``), the counts over the window against ``∫ω dt · direction ·
  gear_ratio · counts/rev / 2π``: a negative ratio is a wrong ``[wheels.wN] direction``, a ratio
  off by more than :data:`SPEED_TOLERANCE` a wrong ``gear_ratio`` (the value that fits is
  given). Where the link converts both ways itself (ODrive: the drive measures its motor), a
  wrong key cannot show on the bus: the verdict says so, and what the user must see instead
  (the wheel's turns, forward being the direction that drives the robot forward); what the
  user saw, asked afterwards (:func:`ask_seen`), names the key then.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from omr_fw.bringup.arming import ARMED_STILL, Arming, check_still_armed
from omr_fw.bringup.driver import Command, MotorDriver
from omr_fw.config import Config, WheelConfig

#: Relative speed or count mismatch still taken as right.
SPEED_TOLERANCE = 0.1
#: Longest wait for the wheel to stand after the spin [s].
COAST_S = 1.0
#: Below this fraction of the spin speed the wheel counts as standing.
STAND_FRACTION = 0.05
_POSITION_MOD = 1 << 24


@dataclass(frozen=True)
class Finding:
    """One check: passed or not, what was seen, and the configuration key to change (if any).

    ``checked`` False: the bus cannot tell, and ``text`` says what the user must look at.
    """

    ok: bool
    text: str
    key: str = ""
    value: str = ""
    checked: bool = True


@dataclass(frozen=True)
class SpinResult:
    """What the spin measured and concluded."""

    wheel: int
    commanded_rad_s: float
    measured_rad_s: float
    #: The wheel's angle over the whole run by its feedback (the firmware's belief) [rad].
    turned_rad: float
    findings: tuple[Finding, ...]

    @property
    def ok(self) -> bool:
        """Every check passed."""
        return all(f.ok for f in self.findings)

    @property
    def expected_turns(self) -> float:
        """Wheel turns by its feedback, positive forward: what a user watching should see."""
        return self.turned_rad / (2.0 * math.pi)


class SpinTest:
    """The procedure; :attr:`result` is set when it ends."""

    def __init__(self, driver: MotorDriver, cfg: Config, wheel: int, speed_rad_s: float,
                 duration_s: float) -> None:
        self.driver = driver
        self.cfg = cfg
        self.index = wheel - 1
        self.speed_rad_s = speed_rad_s
        self.arming = Arming(driver, f"motors test --wheel {wheel}")
        period = driver.period_s
        self._spin_ticks = max(2, math.ceil(duration_s / period))
        self._coast_ticks = math.ceil(COAST_S / period)
        cmd = [0.0, 0.0, 0.0, 0.0]
        cmd[self.index] = speed_rad_s
        self._spin = Command(wheel_rad_s=(cmd[0], cmd[1], cmd[2], cmd[3]), armed=True)
        self._t0 = -1
        self._last_rx = -1
        self._prev_speed = 0.0
        self._turned_rad = 0.0
        #: (tick, speed [rad/s], counts) of each new feedback frame in the measuring window.
        self.window: list[tuple[int, float, int]] = []
        self.result: SpinResult | None = None

    def step(self, tick: int) -> Command | None:
        """Arm, spin, coast; None (done) once the wheel stands or the coast times out."""
        cmd = self.arming.step(tick)
        if cmd is not None:
            return cmd
        if self._t0 < 0:
            self._t0 = tick
            self._last_rx = self.driver.link.rx_tick[self.index]
        check_still_armed(self.driver, self.arming.where)
        age = tick - self._t0
        self._sample(age)
        if age < self._spin_ticks:
            return self._spin
        link = self.driver.link
        standing = abs(link.speed_rad_s[self.index]) < STAND_FRACTION * abs(self.speed_rad_s)
        if (standing and age > self._spin_ticks) or age >= self._spin_ticks + self._coast_ticks:
            self.result = self._verdict()
            return None
        return ARMED_STILL

    def _sample(self, age: int) -> None:
        link = self.driver.link
        i = self.index
        rx = link.rx_tick[i]
        if rx == self._last_rx:
            return
        dt = (rx - self._last_rx) * self.driver.period_s
        speed = link.speed_rad_s[i]
        self._turned_rad += 0.5 * (speed + self._prev_speed) * dt
        self._prev_speed = speed
        self._last_rx = rx
        if self._spin_ticks // 2 <= age <= self._spin_ticks:
            self.window.append((rx, speed, link.position_counts[i]))

    def _verdict(self) -> SpinResult:
        n = self.index + 1
        cmd = self.speed_rad_s
        w = self.window
        if len(w) < 2:
            finding = _wrong(f"wheel {n} sent fewer than two feedback frames while "
                                     "spinning: no measurement")
            return SpinResult(n, cmd, math.nan, self._turned_rad, (finding,))
        mean = sum(s for _, s, _ in w) / len(w)
        findings = [self._follows(n, cmd, mean)]
        if self.driver.link.counts_check_mounting:
            findings.extend(self._mounting(n))
        else:
            findings.append(self._watch(n))
        return SpinResult(n, cmd, mean, self._turned_rad, tuple(findings))

    @staticmethod
    def _follows(n: int, cmd: float, mean: float) -> Finding:
        seen = f"commanded {cmd:+.3g} rad/s, measured {mean:+.3g} rad/s"
        if mean * cmd <= 0.0 and abs(mean) > STAND_FRACTION * abs(cmd):
            return _wrong(f"wheel {n} turns against its setpoint ({seen}): the motor "
                                  "controller's own direction setting or wiring is reversed")
        ratio = mean / cmd
        if abs(ratio - 1.0) > SPEED_TOLERANCE:
            return _wrong(f"wheel {n} does not follow its setpoint ({seen}, "
                                  f"{ratio:.0%}): the controller limits or scales its speed "
                                  "(its speed limit, encoder or gear setting) or the wheel is "
                                  "loaded")
        return _right(f"wheel {n} follows its setpoint ({seen})")

    def _mounting(self, n: int) -> list[Finding]:
        wheel = self.cfg.wheels.as_tuple()[self.index]
        cpr = self.cfg.robot.encoder_counts_per_rev
        w = self.window
        angle = sum(0.5 * (w[j][1] + w[j - 1][1]) * (w[j][0] - w[j - 1][0])
                    for j in range(1, len(w))) * self.driver.period_s
        counts = (w[-1][2] - w[0][2] + _POSITION_MOD // 2) % _POSITION_MOD - _POSITION_MOD // 2
        expected = angle * wheel.direction * wheel.gear_ratio * cpr / (2.0 * math.pi)
        if expected == 0.0:
            return [_wrong(f"wheel {n} did not turn: no encoder check")]
        ratio = counts / expected
        seen = (f"{counts} encoder counts where direction {wheel.direction:+d} and gear "
                f"{wheel.gear_ratio:g} expect {expected:.0f}")
        out = []
        if ratio < 0.0:
            out.append(_wrong(f"wheel {n}'s motor turns the other way ({seen})",
                               f"wheels.w{n}.direction", str(-wheel.direction)))
        gear = abs(ratio) * wheel.gear_ratio
        if abs(abs(ratio) - 1.0) > SPEED_TOLERANCE:
            out.append(_wrong(f"wheel {n}'s motor turns {abs(ratio):.3g} times as far "
                                      f"as configured ({seen})",
                               f"wheels.w{n}.gear_ratio", f"{gear:.4g}"))
        if not out:
            out.append(_right(f"wheel {n}'s direction and gear ratio match ({seen})"))
        return out

    def _watch(self, n: int) -> Finding:
        turns = self._turned_rad / (2.0 * math.pi)
        way = "forward" if turns >= 0.0 else "backward"
        text = (f"direction and gear ratio cannot be checked on this bus (the drive measures "
                f"its motor; wheels.w{n}.gear_ratio and direction convert both ways): wheel {n} "
                f"should have turned {abs(turns):.2f} turns {way} (forward = driving the robot "
                f"forward); if it turned the other way, flip wheels.w{n}.direction; if k times "
                f"as far, divide wheels.w{n}.gear_ratio by k")
        return Finding(ok=True, text=text, checked=False)


def _right(text: str) -> Finding:
    return Finding(ok=True, text=text)


def _wrong(text: str, key: str = "", value: str = "") -> Finding:
    return Finding(ok=False, text=text, key=key, value=value)


#: Answers asked for at most this many times before the check stays unchecked.
ASK_TRIES = 3


def judge_seen(answer: str, expected_turns: float, wheel: WheelConfig,
               n: int) -> Finding | None:
    """What the user saw wheel ``n`` do, against the turns its feedback says, as a finding.

    ``answer``: ``y``/``yes`` (as expected), ``b``/``backward`` (as far, the other way), or the
    turns counted (negative = backward). None for an answer of none of these forms. The wheel
    turned ``k = seen / expected`` times what the configuration makes of the drive's turns:
    ``k < 0`` is a mirrored ``direction``, ``|k|`` off by more than :data:`SPEED_TOLERANCE` a
    ``gear_ratio`` ``|k|`` times too large.
    """
    text = answer.strip().lower()
    if text in ("y", "yes"):
        seen = expected_turns
    elif text in ("b", "backward", "backwards"):
        seen = -expected_turns
    else:
        try:
            seen = float(text)
        except ValueError:
            return None
        if not math.isfinite(seen):
            return None
    if expected_turns == 0.0:
        return _wrong(f"wheel {n} did not turn by its feedback: nothing to compare")
    k = seen / expected_turns
    said = f"seen {seen:+.2f} turns where the feedback says {expected_turns:+.2f}"
    if k < 0.0:
        return _wrong(f"wheel {n} turns the other way ({said})", f"wheels.w{n}.direction",
                      str(-wheel.direction))
    if k == 0.0:
        return _wrong(f"wheel {n} did not turn although its drive did ({said}): check the "
                      "coupling between motor and wheel")
    if abs(k - 1.0) > SPEED_TOLERANCE:
        return _wrong(f"wheel {n} turns {k:.3g} times as far as configured ({said})",
                      f"wheels.w{n}.gear_ratio", f"{wheel.gear_ratio / k:.4g}")
    return _right(f"wheel {n}'s direction and gear ratio match what was seen ({said})")


def ask_seen(result: SpinResult, wheel: WheelConfig, ask: Callable[[str], str]) -> Finding | None:
    """Ask the user what wheel ``result.wheel`` did (``ask`` prompts, as :func:`input` does).

    None when :data:`ASK_TRIES` answers are all unreadable (the check stays unchecked).
    """
    n = result.wheel
    turns = result.expected_turns
    question = (f"did wheel {n} turn about {abs(turns):.2f} turns "
                f"{'forward' if turns >= 0.0 else 'backward'}? [y]es, [b]ackward, or the turns "
                "you saw (negative = backward): ")
    for _ in range(ASK_TRIES):
        finding = judge_seen(ask(question), turns, wheel, n)
        if finding is not None:
            return finding
    return None
