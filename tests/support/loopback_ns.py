"""python-can's udp_multicast confined to a network namespace that has nothing but loopback.

udp_multicast cannot be told which interface to use and otherwise follows the default route off
the machine. A test module that uses it marks its tests with :data:`needs_namespace` (they
skip unless the process sees only ``lo``) and has one test that calls
:func:`rerun_in_loopback_namespace`, which runs the module again under ``unshare`` where
``ip link set lo up`` and ``ip route add 224.0.0.0/4 dev lo`` give the IPv4 group a route
onto loopback.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.realbus import report


def loopback_only() -> bool:
    """Whether this process's network namespace has no interface but ``lo``."""
    return [name for _, name in socket.if_nameindex()] == ["lo"]


needs_namespace = pytest.mark.skipif(
    not loopback_only(), reason="udp_multicast runs only in a network namespace with nothing "
    "but loopback (the module's in_a_loopback_only_namespace test starts one)")


def _unshare_flags() -> str:
    """``-n`` as root; otherwise ``-rn``, a user namespace too, so no root is needed."""
    return "-n" if os.geteuid() == 0 else "-rn"


def rerun_in_loopback_namespace(module: Path, capsys: pytest.CaptureFixture[str], *,
                                passed: int | None, report_marker: str) -> None:
    """Run ``module`` again inside a loopback-only namespace: every test must pass, none skip.

    ``passed``: how many tests must pass there (None: at least one). Output lines holding
    ``report_marker`` are reported from the inner run.
    """
    if loopback_only():
        pytest.skip("already inside the namespace")
    if importlib.util.find_spec("msgpack") is None:
        pytest.skip("python-can's udp_multicast needs msgpack (pip install msgpack)")
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs unshare(1) and ip(8) for a loopback-only network namespace")
    flags = _unshare_flags()
    probe = subprocess.run(["unshare", flags, "true"], check=False, capture_output=True,
                           text=True)
    if probe.returncode != 0:
        pytest.skip(f"unshare {flags} is refused here: {probe.stderr.strip()}")
    inner = (f"ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec {sys.executable} "
             f"-m pytest -q -p no:cacheprovider -rs {module} -k 'not in_a_loopback_only'")
    res = subprocess.run(["unshare", flags, "sh", "-c", inner], check=False,
                         capture_output=True, text=True, cwd=module.parents[2], timeout=600)
    summary = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else ""
    assert res.returncode == 0, res.stdout + res.stderr
    expected = "passed" if passed is None else f"{passed} passed"
    assert expected in summary, res.stdout + res.stderr
    assert "skipped" not in summary, res.stdout + res.stderr
    for line in res.stdout.splitlines():
        at = line.find(report_marker)
        if at >= 0:
            report(capsys, line[at:].strip())
