"""The error tree: every error the user can cause names what is wrong and where.

The CLI catches :class:`OmrError` and prints ``error: <what>, <where>`` with a non-zero exit, so
no subclass message should be a bare traceback-style text: say what and where.
"""

from __future__ import annotations


class OmrError(Exception):
    """Base of every error omr-fw raises on purpose.

    ``where`` names the place (a file, a file and key, a flag, a bus channel) so the CLI can print
    ``error: <what>, <where>``.
    """

    exit_code = 1

    def __init__(self, what: str, where: str | None = None) -> None:
        self.what = what
        self.where = where
        super().__init__(f"{what}, {where}" if where else what)


class ConfigError(OmrError):
    """A configuration file or ``--set`` override is invalid."""

    exit_code = 2


class UsageError(OmrError):
    """A command-line flag is missing, contradictory or malformed."""

    exit_code = 2


class TablesError(OmrError):
    """A tables file is missing, corrupted, truncated, foreign or does not match the config."""

    exit_code = 3


class DesignError(OmrError):
    """The controller design cannot be computed for this trajectory and these parameters."""

    exit_code = 3


class ProtocolError(OmrError):
    """The DBC file lacks what the firmware needs, or a frame definition is inconsistent."""

    exit_code = 4


class BusError(OmrError):
    """The CAN bus cannot be opened or used."""

    exit_code = 5


class MotorCheckError(OmrError):
    """A motor bring-up check failed: a controller is missing, does not arm, or disagrees."""

    exit_code = 10
