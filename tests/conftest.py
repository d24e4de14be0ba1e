"""Shared fixtures: a CLI runner that captures exit code, stdout and stderr in-process.

Hypothesis runs without its per-example deadline: tests assert behaviour, never speed, and a
shared machine under load takes longer than the default 200 ms for an example now and then.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import pytest
from hypothesis import settings

from omr_fw.cli import main

settings.register_profile("omr-fw", deadline=None)
settings.load_profile("omr-fw")


@dataclasses.dataclass
class CliResult:
    code: int
    out: str
    err: str


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., CliResult]:
    def run(*argv: str) -> CliResult:
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse errors and --help/--version
            code = int(exc.code or 0)
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


def pytest_configure(config: pytest.Config) -> None:
    """Register the ``socketcan`` marker (the project's markers live in pyproject.toml)."""
    config.addinivalue_line(
        "markers", "socketcan: runs on SocketCAN vcan0; where the kernel has no CAN, "
                   "tests/system/test_socketcan_vm.py runs these in a VM (pytest -m socketcan)")
