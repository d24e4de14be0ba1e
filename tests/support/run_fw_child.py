"""Child process for tests of ``omr-fw run``: the real CLI against a scripted fake robot.

usage: run_fw_child.py TABLES OUT.json [RAISE_AT_TICK]

Runs ``omr-fw run -i virtual`` in this process (python-can's virtual bus does not cross
processes) with the fake motor/pose node on the same channel, then writes every command frame
the fake node saw to OUT.json. With RAISE_AT_TICK the firmware's tick raises there, as a bug
would.
"""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from omr_fw.cli import main
from omr_fw.runtime.firmware import Firmware
from tests.support.fake_nodes import FakeRobot


def run() -> int:
    tables, out = sys.argv[1], sys.argv[2]
    if len(sys.argv) > 3:
        raise_at = int(sys.argv[3])
        original = Firmware.tick

        def tick(self: Firmware, k: int) -> None:
            if k == raise_at:
                raise RuntimeError("injected failure in the tick")
            original(self, k)

        Firmware.tick = tick  # type: ignore[method-assign]
    robot = FakeRobot("run-child", pose=(0.0, 0.0, 0.0)).start()
    code = 99
    try:
        # Second-long watchdogs: a stalled thread on a shared machine must not fault the run;
        # watchdog timing is tested on the simulated clock.
        code = main(["run", "-i", "virtual", "-c", "run-child", "--tables", tables,
                     "--autostart", "--blackbox", str(Path(out).with_suffix(".csv")),
                     "--set", "timeouts.pose_timeout_s=1.0",
                     "--set", "timeouts.feedback_timeout_s=1.0",
                     # the fake robot turns its wheels but keeps its pose: not slip (a
                     # tolerance beyond the safety bound: the monitor is off, by name)
                     "--set", 'unsafe.allow=["monitor.slip_tolerance_m_s"]',
                     "--set", "monitor.slip_tolerance_m_s=100"])
    finally:
        # A signal after the command returned is for this harness's epilogue, not omr-fw's:
        # ignored, so the records and the exit code are written whatever an operator presses.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        robot.stop()
        Path(out).write_text(json.dumps([[r.t_s, r.name, r.values] for r in robot.records]))
        print(f"child exit {code}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(run())
