"""Fixed reaction times of the firmware, for the code that judges it from outside.

Most of what sets how fast the firmware reacts is configuration (the timeouts, the ``monitor``
section). These few numbers are fixed by design. They are stated here, public and once, so that
the firmware uses them and the emulator's expected fault reactions (:mod:`hil.faults`) and the
review harness (:mod:`hil.review`) reckon with the same numbers without reaching into the
monitors or a command.
"""

from __future__ import annotations

#: Length of the slip monitor's comparison window [s]: long enough that a millimetre of pose
#: noise differentiates to a few mm/s (σ·√2 / window), short against the trip time. A frozen
#: pose trips ``wheel_slip`` within ``monitor.slip_time_s`` plus this window (and a tick or two).
SLIP_WINDOW_S = 0.25

#: A stop request older than this with the loop not out yet: a further signal aborts the tick
#: [s] (:class:`omr_fw.runtime.signals.StopRequest`, ``omr-fw run``).
STUCK_S = 1.0
