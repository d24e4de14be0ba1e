"""``omr-fw host drive`` from the keyboard: the loop on a simulated clock, the status line, the
shell under a pseudo-terminal (keys, q, SIGTERM, SIGHUP, the terminal going away), and the
refusals (no terminal, mixed flags)."""

from __future__ import annotations

import contextlib
import errno
import itertools
import os
import pty
import select
import signal
import subprocess
import sys
import termios
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from omr_fw.commands._keyboard_drive import (
    END_OF_INPUT,
    INTERRUPTED,
    QUIT,
    KeyboardSession,
    drive_terminal,
    keyboard_loop,
)
from omr_fw.commands._teleop import FIRST_HOLD_S, LEVELS, REPEAT_HOLD_S, START_LEVEL, Teleop
from omr_fw.commands._terminal import TerminalOut, terminal_read
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import (
    FirmwareStatusReceiver,
    HostCommandTransmitter,
    StatusTransmitter,
)
from omr_fw.protocol.host_velocity import HostVelocityTransmitter

DB = load_dbc()
CODECS = build_codecs(DB)
STEP_V = 0.3 * START_LEVEL / LEVELS
INTERVAL_S = 0.05
OMR_FW = str(Path(sys.executable).parent / "omr-fw")


def session() -> KeyboardSession:
    return KeyboardSession(Teleop(0.3, 1.0), HostVelocityTransmitter(DB, CODECS),
                           HostCommandTransmitter(DB, CODECS), FirmwareStatusReceiver(DB, CODECS),
                           interval_s=INTERVAL_S)


def cantools_decoded(frames: list[tuple[int, bytes]]) -> list[object]:
    """What cantools makes of the frames: (vx, vy, omega) of HostVelocity, Host_Command's name."""
    out: list[object] = []
    for fid, data in frames:
        msg = DB.get_message_by_frame_id(fid)
        values = msg.decode(bytes(data), decode_choices=True)
        if msg.name == "HostVelocity":
            out.append((round(values["Host_Vx"], 4), round(values["Host_Vy"], 4),
                        round(values["Host_Omega"], 4)))
        else:
            out.append(str(values["Host_Command"]))
    return out


class FakeTerminal:
    """A simulated clock and a script of (time, bytes) the terminal delivers."""

    def __init__(self, script: list[tuple[float, bytes]], *, end_s: float | None = None,
                 interrupt_at_s: float | None = None) -> None:
        self.now = 0.0
        self.script = sorted(script)
        self.end_s = end_s
        self.interrupt_at_s = interrupt_at_s
        self.sent: list[tuple[float, int, bytes]] = []
        self.shown: list[str] = []

    def clock(self) -> float:
        return self.now

    def read(self, timeout_s: float) -> bytes | None:
        until = self.now + timeout_s
        if self.interrupt_at_s is not None and until >= self.interrupt_at_s:
            self.now = self.interrupt_at_s
            raise KeyboardInterrupt
        if self.script and self.script[0][0] <= until:
            at, data = self.script.pop(0)
            self.now = max(self.now, at)
            return data
        if self.end_s is not None and until >= self.end_s:
            self.now = self.end_s
            return b""
        self.now = until
        return None

    def send(self, frame: tuple[int, bytearray], _what: str) -> None:
        self.sent.append((self.now, frame[0], bytes(frame[1])))

    def run(self, s: KeyboardSession, recv: Callable[[], can.Message | None] = lambda: None
            ) -> str:
        return keyboard_loop(s, read=self.read, recv=recv, send=self.send,
                             show=self.shown.append, clock=self.clock)

    def velocities(self) -> list[tuple[float, object]]:
        vel_id = DB.get_message_by_name("HostVelocity").frame_id
        return [(t, v) for (t, fid, _d), v in zip(self.sent, cantools_decoded(
            [(fid, d) for _t, fid, d in self.sent]), strict=True) if fid == vel_id]


def held(start_s: float, end_s: float, key: bytes, *, delay_s: float = 0.5,
         interval_s: float = 0.04) -> list[tuple[float, bytes]]:
    """A key held from ``start_s`` to ``end_s`` as a terminal reports it."""
    n = int((end_s - start_s - delay_s) / interval_s) + 1
    return [(start_s, key)] + [(start_s + delay_s + i * interval_s, key) for i in range(n)]


def test_frames_go_out_every_interval_keys_or_not_and_q_ends_with_zeros_and_stop() -> None:
    ft = FakeTerminal([*held(1.0, 2.0, b"w"), (3.0, b"q")])
    assert ft.run(session()) == QUIT
    vel = ft.velocities()
    times = [t for t, _ in vel[:-2]]
    assert times[0] == 0.0
    assert all(abs(b - a - INTERVAL_S) < 1e-9 for a, b in itertools.pairwise(times))
    assert 3.0 - INTERVAL_S - 1e-9 <= times[-1] <= 3.0 + 1e-9
    moving = [t for t, v in vel[:-2] if v == (STEP_V, 0.0, 0.0)]
    assert moving[0] == pytest.approx(1.0)
    # the last repeat is at 1.98: the robot is commanded until 0.3 s later, no gap before
    last_repeat_s = held(1.0, 2.0, b"w")[-1][0]
    assert moving[-1] == pytest.approx(max(t for t in times if t < last_repeat_s + REPEAT_HOLD_S))
    assert len(moving) == len([t for t in times if 1.0 <= t < last_repeat_s + REPEAT_HOLD_S])
    assert all(v == (0.0, 0.0, 0.0) for t, v in vel[:-2] if t not in moving)
    assert cantools_decoded([(fid, d) for _t, fid, d in ft.sent])[-4:] == [
        (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "Stop", "Stop"]
    assert ft.sent[-1][0] == pytest.approx(3.0)


def test_a_tap_moves_for_the_first_hold_and_space_stops_before_it_runs_out() -> None:
    ft = FakeTerminal([(0.5, b"d"), (2.0, b"d"), (2.2, b" ")], end_s=3.0)
    assert ft.run(session()) == END_OF_INPUT
    moving = [t for t, v in ft.velocities() if v == (0.0, -STEP_V, 0.0)]
    assert moving[0] == pytest.approx(0.5)     # the frame due with the key carries it
    first = [t for t in moving if t < 2.0]
    assert 0.5 + FIRST_HOLD_S - INTERVAL_S - 1e-9 <= first[-1] < 0.5 + FIRST_HOLD_S
    assert [t for t in moving if t >= 2.0] == pytest.approx([2.0, 2.05, 2.1, 2.15])
    assert ft.velocities()[-1][1] == (0.0, 0.0, 0.0)


def test_a_lone_esc_quits_after_its_timeout_and_an_arrow_does_not() -> None:
    ft = FakeTerminal([(0.5, b"\x1b[A"), (1.0, b"\x1b")])
    assert ft.run(session()) == QUIT
    vel = ft.velocities()
    assert (STEP_V, 0.0, 0.0) in [v for _, v in vel]
    assert 1.0 < ft.now < 1.2


@pytest.mark.parametrize("end", ["interrupt", "eof"])
def test_ctrl_c_and_the_end_of_input_stop_with_zeros_then_stop(end: str) -> None:
    script = held(0.0, 3.0, b"\x1b[D")
    ft = (FakeTerminal(script, interrupt_at_s=1.0) if end == "interrupt"
          else FakeTerminal(script[:12], end_s=1.0))
    assert ft.run(session()) == (INTERRUPTED if end == "interrupt" else END_OF_INPUT)
    decoded = cantools_decoded([(fid, d) for _t, fid, d in ft.sent])
    assert (0.0, STEP_V, 0.0) in decoded
    assert decoded[-4:] == [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "Stop", "Stop"]
    assert ft.shown[-1].startswith("cmd +0.00 +0.00 +0.00")


def test_a_send_error_still_tries_the_stop_frames() -> None:
    ft = FakeTerminal([(0.0, b"w")])
    tries: list[str] = []

    def send(frame: tuple[int, bytearray], what: str) -> None:
        tries.append(what)
        if len(tries) == 3:
            raise OSError("bus gone")

    with pytest.raises(OSError, match="bus gone"):
        keyboard_loop(session(), read=ft.read, recv=lambda: None, send=send,
                      show=ft.shown.append, clock=ft.clock)
    assert tries == ["HostVelocity"] * 5 + ["HostCommand Stop"] * 2


def test_the_status_line_shows_the_command_the_step_and_the_firmware() -> None:
    s = session()
    assert s.status_line() == f"cmd +0.00 +0.00 +0.00 step {START_LEVEL}/{LEVELS} | no FwStatus"
    fw = StatusTransmitter(DB, CODECS)
    incoming: list[tuple[int, bytes]] = []

    def keep(frame: tuple[int, bytearray]) -> None:
        incoming.append((frame[0], bytes(frame[1])))    # a copy: the buffers are reused

    keep(fw.status_frame(7, 0, 0, 10))
    keep(fw.pose_frame(1.25, -0.5, 0.125))
    keep(fw.velocity_frame(0.09, 0.0, -0.3))
    keep(fw.status_frame(5, 6, 0, 11))
    s.keys(b"w+", 0.0)
    s.due(0.0)
    msgs = [can.Message(arbitration_id=fid, data=bytes(d), is_extended_id=False)
            for fid, d in incoming[:3]]
    for m in msgs:
        s.firmware(m)
    assert s.status_line() == (f"cmd +0.12 +0.00 +0.00 step {START_LEVEL + 1}/{LEVELS} | "
                               "Velocity | pose 1.250 -0.500 +0.125 | vel +0.09 +0.00 -0.30")
    s.firmware(can.Message(arbitration_id=incoming[3][0], data=incoming[3][1],
                           is_extended_id=False))
    assert " | Fault fault=MotorFault | " in s.status_line()


# -- the shell under a pseudo-terminal -----------------------------------------------------------

class Pty:
    """A pseudo-terminal whose output a thread drains (a full pty would block the writer)."""

    def __init__(self) -> None:
        self.master, self.slave = pty.openpty()
        termios.tcsetattr(self.slave, termios.TCSANOW, termios.tcgetattr(self.slave))
        self.saved = termios.tcgetattr(self.slave)
        self.output = bytearray()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if ready:
                try:
                    self.output += os.read(self.master, 4096)
                except OSError:
                    return

    def close(self) -> None:
        self._stop.set()
        self._reader.join()
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.fixture
def term() -> Iterator[Pty]:
    p = Pty()
    yield p
    p.close()


class Listener:
    """The virtual bus the robot would be on: every frame the drive sends, in order."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.frames: list[tuple[int, bytes]] = []

    def take(self) -> list[object]:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.frames.append((msg.arbitration_id, bytes(msg.data)))
        return cantools_decoded(self.frames)


def wait_until(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    """Poll ``condition`` (no speed asserted: a generous limit only catches a hang)."""
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.02)


def run_in_terminal(term: Pty, channel: str, actions: Callable[[Listener], None]) -> tuple[
        str, list[object]]:
    """Run the shell in this (main) thread on the pty while ``actions`` types from another."""
    listener = Listener(channel)
    bus = can.Bus(interface="virtual", channel=channel)
    s = session()
    errors: list[BaseException] = []

    def act() -> None:
        try:
            actions(listener)
        except BaseException as exc:
            errors.append(exc)
            os.write(term.master, b"q")

    typist = threading.Thread(target=act, daemon=True)
    typist.start()
    try:
        reason = drive_terminal(
            s, bus, in_fd=term.slave, out=TerminalOut(term.slave),
            send=lambda f, _w: bus.send(can.Message(arbitration_id=f[0], data=bytes(f[1]),
                                                    is_extended_id=False)),
            clock=time.monotonic)
    finally:
        typist.join(10.0)
        bus.shutdown()
    decoded = listener.take()
    listener.bus.shutdown()
    if errors:
        raise errors[0]
    return reason, decoded


def hold_until(master: int, key: bytes, condition: Callable[[], bool],
               timeout_s: float = 10.0) -> None:
    """Type ``key`` every 0.1 s, as a held key repeats, until ``condition`` (a loaded machine
    that stalls the drive longer than a hold only delays this)."""
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, "timed out"
        os.write(master, key)
        time.sleep(0.1)


def type_and_see_motion(term: Pty, listener: Listener) -> None:
    wait_until(lambda: len(listener.take()) >= 2)           # zeros before any key
    assert set(listener.take()) == {(0.0, 0.0, 0.0)}
    mode = termios.tcgetattr(term.slave)
    assert not mode[3] & (termios.ICANON | termios.ECHO | termios.ISIG)
    hold_until(term.master, b"\x1b[A", lambda: (STEP_V, 0.0, 0.0) in listener.take())
    hold_until(term.master, b",", lambda: {(0.0, 0.0, 0.3), (STEP_V, 0.0, 0.3)} & set(
        listener.take()) != set())


def test_keys_in_a_terminal_move_the_commands_and_q_ends_with_zeros_and_the_mode_back(
        term: Pty) -> None:
    def actions(listener: Listener) -> None:
        type_and_see_motion(term, listener)
        os.write(term.master, b"q")

    reason, decoded = run_in_terminal(term, "kbd-q", actions)
    assert reason == QUIT
    assert decoded[-4:] == [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "Stop", "Stop"]
    assert termios.tcgetattr(term.slave) == term.saved
    assert b"cmd +0.09 +0.00 +0.00" in term.output


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_ends_the_terminal_drive_with_zeros_and_the_mode_back(term: Pty,
                                                                       sig: int) -> None:
    def actions(listener: Listener) -> None:
        type_and_see_motion(term, listener)
        os.kill(os.getpid(), sig)

    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    reason, decoded = run_in_terminal(term, f"kbd-{int(sig)}", actions)
    assert reason == INTERRUPTED
    assert decoded[-4:] == [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "Stop", "Stop"]
    assert termios.tcgetattr(term.slave) == term.saved
    assert {s: signal.getsignal(s) for s in old} == old


def test_the_terminal_going_away_ends_the_drive_with_zeros(term: Pty) -> None:
    def actions(listener: Listener) -> None:
        type_and_see_motion(term, listener)
        term._stop.set()
        term._reader.join()
        os.close(term.master)

    reason, decoded = run_in_terminal(term, "kbd-hangup", actions)
    assert reason == END_OF_INPUT
    assert decoded[-4:] == [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "Stop", "Stop"]


def test_a_read_error_eio_is_the_end_of_input_and_other_errors_propagate(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """EIO: the terminal is gone, or the drive was left in an orphaned background group."""
    r, w = os.pipe()
    try:
        os.write(w, b"w")
        read = terminal_read(r)
        failure = [errno.EIO]

        def failing_read(_fd: int, _n: int) -> bytes:
            raise OSError(failure[0], os.strerror(failure[0]))

        monkeypatch.setattr(os, "read", failing_read)
        assert read(0.0) == b""
        failure[0] = errno.EBADF
        with pytest.raises(OSError, match=os.strerror(errno.EBADF)):
            read(0.0)
    finally:
        os.close(r)
        os.close(w)


def pump(master: int, out: bytearray, needle: bytes | None, key: bytes = b"") -> None:
    """Read the child's output into ``out`` until ``needle`` shows (None: to its end), typing
    ``key`` every 0.1 s meanwhile (a held key)."""
    end = time.monotonic() + 30.0
    while needle is None or needle not in out:
        assert time.monotonic() < end, f"timed out; output {bytes(out)!r}"
        if key:
            os.write(master, key)
        ready, _, _ = select.select([master], [], [], 0.1)
        if ready:
            try:
                out += os.read(master, 4096)
            except OSError:     # EIO: the child exited, the terminal has no other user
                return


@pytest.mark.parametrize("finish", ["q", "hangup"])
def test_the_command_in_a_terminal_quits_on_q_and_exits_on_a_hangup(finish: str) -> None:
    """The real ``omr-fw host drive`` as a child on its own controlling terminal."""
    pid, master = pty.fork()
    if pid == 0:            # the child: its stdin/stdout are the pty, its controlling tty
        os.execv(OMR_FW, [OMR_FW, "host", "drive", "-i", "virtual", "-c", "kbd-child",
                          "--set", "drive.velocity_mode=false"])
    out = bytearray()
    pump(master, out, b"cmd +0.00")
    assert b"note: drive.velocity_mode is false in " in out
    pump(master, out, b"cmd +0.09 +0.00 +0.00", key=b"w")
    if finish == "q":
        os.write(master, b"q")
        pump(master, out, None)
        assert b"then zero and Stop on virtual:kbd-child (quit key)" in out
        _, status = os.waitpid(pid, 0)
        os.close(master)
    else:
        os.close(master)    # the kernel hangs the terminal up: SIGHUP, then EIO
        _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status), f"{finish}: ended by signal {os.WTERMSIG(status)}"
    assert os.WEXITSTATUS(status) == 0


# -- refusals ------------------------------------------------------------------------------------

def test_without_a_terminal_it_says_so_and_points_at_the_script_form(
        cli: Callable[..., Any], monkeypatch: pytest.MonkeyPatch) -> None:
    with Path(os.devnull).open() as devnull:
        monkeypatch.setattr(sys, "stdin", devnull)
        result = cli("host", "drive", "-i", "virtual", "-c", "kbd-no-tty")
    assert result.code == 2
    err = result.err.strip()
    assert err.startswith("error: ")
    assert "\n" not in err
    assert "terminal" in err
    assert "--for S" in err
    assert err.endswith("stdin (not a terminal)")


def test_without_a_terminal_the_process_exits_2() -> None:
    proc = subprocess.run([OMR_FW, "host", "drive", "-i", "virtual", "-c", "kbd-no-tty"],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60,
                          check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().endswith("stdin (not a terminal)")


@pytest.mark.parametrize(("flags", "where"), [
    (["--keyboard", "--vx", "0.1"], "flag --keyboard"),
    (["--keyboard", "--for", "1"], "flag --keyboard"),
    (["--vx", "0.1"], "flag --for"),
    (["--keyboard", "--interval", "0.15"], "flag --interval"),
    (["--keyboard", "--counter", "-1"], "flag --counter")])
def test_mixed_or_bad_keyboard_flags_are_refused(flags: list[str], where: str,
                                                 cli: Callable[..., Any],
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    master, slave = pty.openpty()
    try:
        with os.fdopen(os.dup(slave)) as tty_in:
            monkeypatch.setattr(sys, "stdin", tty_in)
            result = cli("host", "drive", "-i", "virtual", "-c", "kbd-flags", *flags)
    finally:
        os.close(master)
        os.close(slave)
    assert result.code == 2
    err = result.err.strip()
    assert err.startswith("error: ")
    assert "\n" not in err
    assert err.endswith(where)
