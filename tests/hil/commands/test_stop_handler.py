"""omr-hil's stop on SIGINT/SIGTERM: the handler never waits for the lock it may interrupt."""

from __future__ import annotations

import subprocess
import sys

#: The handler called while the main thread holds the event's lock, as a signal arriving
#: inside ``stop.wait()`` finds it; run in a child so a deadlock fails the test, not the run.
CHILD = """
import signal, threading
from hil.commands._realtime import stop_handler
stop = threading.Event()
with stop._cond:
    stop_handler(stop)(signal.SIGTERM, None)
assert stop.wait(5.0), "the stop request was lost"
print("stopped")
"""


def test_a_signal_inside_stop_wait_sets_the_stop_without_a_deadlock() -> None:
    try:
        res = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True,
                             timeout=30, check=False)
    except subprocess.TimeoutExpired:
        raise AssertionError("the handler deadlocked on the event's lock") from None
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "stopped"
