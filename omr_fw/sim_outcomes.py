"""The exit codes of ``omr-fw sim`` and ``omr-fw tune``, by the outcome of a simulated run.

Here, not in :mod:`hil.outcome` (which judges a run): the command modules need the table to build
their help, and the firmware's command line must not import the emulator package.
"""

from __future__ import annotations

#: Exit code of each outcome (hil.outcome says what each means).
EXIT_CODES = {"finished": 0, "faults_as_expected": 0, "faulted": 6, "not_started": 7,
              "unexpected_reaction": 8, "incomplete": 9}

#: The whole exit-code table, for the commands' help epilog.
EXIT_CODE_HELP = """\
exit codes:
  0    the mission finished, or every judged injected fault got its expected reaction
  1    an error (the message says which)
  2    bad flags or configuration
  3    bad tables, or no controller design for this trajectory
  4    the DBC lacks what the firmware needs
  5    the CAN bus cannot be opened or used
  6    the firmware faulted and no injected fault explains it
  7    the mission never started (Start refused, or pose/feedback never fresh)
  8    an injected fault did not get its expected reaction
  9    the run ended before the mission finished
  130  interrupted (Ctrl-C)"""
