"""A fixed pure-Python workload, timed: how fast this interpreter runs here, as one figure.

Run on the host and inside the SocketCAN VM (``tests/vm/run-in-vm.sh``), the ratio of the two
times is the VM's slowdown against the host at that moment, which is what decides whether the
VM's real-time runs keep up. The workload is the kind of code the firmware and the emulator
run per frame (integer arithmetic, attribute and dict access, small tuples, method calls), so
the ratio predicts their slowdown better than a clock rate does. The best of a few repeats is
taken: it is the machine's speed, the others include whatever else ran meanwhile.

A second figure times system calls (a datagram through a socket pair and back, as every CAN
frame costs a send and a receive): under qemu's emulation these slow down far more than
interpreted Python does, and a real-time run of two processes on vcan0 is mostly frames.

Prints one line ``omr-speed: <seconds> s python, <seconds> s syscalls`` (best repeats).
"""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Callable

#: Size of the workload: ~15 ms a repeat on a workstation.
ROUNDS = 20_000
#: Datagrams of the system-call figure: ~2 ms a repeat on a workstation.
DATAGRAMS = 2_000
REPEATS = 5
MARK = "omr-speed:"


class _Cell:
    __slots__ = ("count", "last")

    def __init__(self) -> None:
        self.count = 0
        self.last = -1

    def feed(self, value: int) -> int:
        delta = (value - self.last) & 0x0F
        self.last = value
        self.count += 1
        return delta


def workload(rounds: int = ROUNDS) -> int:
    """Deterministic busy work; returns a checksum so that nothing is optimised away."""
    cells = {fid: _Cell() for fid in range(0x181, 0x187)}
    total = 0
    for i in range(rounds):
        fid = 0x181 + i % 6
        delta = cells[fid].feed((i // 6) & 0x0F)
        pair = (i & 0xFF, delta)
        total = (total * 31 + pair[0] + pair[1]) % 1_000_003
    return total + sum(c.count for c in cells.values())


def round_trips(count: int = DATAGRAMS) -> int:
    """``count`` 16-byte datagrams sent and received on a Unix socket pair; bytes received."""
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    got = 0
    with a, b:
        payload = bytes(16)
        for _ in range(count):
            a.send(payload)
            got += len(b.recv(64))
    return got


def best_time_s(work: Callable[[], int] = workload, repeats: int = REPEATS) -> float:
    """The shortest of ``repeats`` timings of ``work`` [s]."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - start)
    return best


def parse(lines: list[str]) -> list[tuple[float, float]]:
    """Every ``omr-speed:`` figure in ``lines`` (console output, in order): (python [s],
    syscalls [s])."""
    out = []
    for line in lines:
        _, mark, rest = line.partition(MARK)
        if mark:
            words = rest.split()
            out.append((float(words[0]), float(words[3])))
    return out


if __name__ == "__main__":
    print(f"{MARK} {best_time_s(workload):.6f} s python, {best_time_s(round_trips):.6f} s "
          "syscalls", flush=True)
    sys.exit(0)
