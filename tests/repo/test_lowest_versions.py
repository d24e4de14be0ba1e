"""The declared lowest dependency versions work, and every dependency installs on aarch64.

Both need what a CI machine has and a developer's may not (a second virtualenv, the package
index), so they run when ``CI=true`` — where a missing piece is a failure, never a skip — and
are skipped with the reason elsewhere.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MIN_VENV = Path(os.environ.get("OMR_MIN_VENV", ROOT / ".venv-min"))
IN_CI = os.environ.get("CI", "").lower() == "true"
#: Tests that are not about the dependencies' APIs, or that start VMs or run for long.
NOT_RERUN = ("tests/repo/test_static_checks.py", "tests/repo/test_lowest_versions.py",
             "tests/system/test_socketcan_vm.py", "tests/hil/test_soak.py")


def declared_minimums() -> dict[str, str]:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    out = {}
    for dep in deps:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)>=([0-9.]+)", dep.replace(" ", ""))
        assert m, f"dependency {dep!r} declares no lowest version"
        out[m.group(1).lower()] = m.group(2)
    return out


def pinned() -> dict[str, str]:
    pins = {}
    for raw in (ROOT / ".ci" / "lowest-versions.txt").read_text().splitlines():
        line = raw.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[name.lower()] = version
    return pins


def test_pins_are_the_declared_minimums() -> None:
    minimums = declared_minimums()
    pins = pinned()
    assert set(pins) == set(minimums)
    for name, low in minimums.items():
        assert pins[name].split(".")[:len(low.split("."))] == low.split("."), (name, low)


def _need_min_venv() -> Path:
    python = MIN_VENV / "bin" / "python"
    if not python.exists():
        if IN_CI:
            pytest.fail(f"no lowest-versions venv at {MIN_VENV}: .ci/run builds it with "
                        ".ci/lowest-versions.sh")
        pytest.skip(f"no lowest-versions venv at {MIN_VENV} (build it: .ci/lowest-versions.sh)")
    return python


def test_lowest_versions_are_installed_there() -> None:
    python = _need_min_venv()
    code = ("import numpy, can, cantools, serial, json; print(json.dumps({'numpy': "
            "numpy.__version__, 'python-can': can.__version__, 'cantools': cantools.__version__,"
            " 'pyserial': serial.__version__}))")
    out = subprocess.run([str(python), "-c", code], capture_output=True, text=True, check=True)
    import json
    assert json.loads(out.stdout) == pinned()


def test_suite_passes_on_the_lowest_versions() -> None:
    python = _need_min_venv()
    ignores = [f"--ignore={name}" for name in NOT_RERUN]
    proc = subprocess.run([str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider", "-x",
                           *ignores, "tests"], cwd=ROOT, capture_output=True, text=True,
                          timeout=1200, check=False)
    tail = "\n".join(proc.stdout.splitlines()[-30:])
    assert proc.returncode == 0, tail + proc.stderr[-2000:]
    assert " passed" in tail


def test_every_dependency_has_an_aarch64_wheel(tmp_path: Path) -> None:
    """A Raspberry Pi installs the runtime dependencies without a compiler."""
    if not IN_CI and not os.environ.get("OMR_NETWORK_TESTS"):
        pytest.skip("needs the package index; runs in CI or with OMR_NETWORK_TESTS=1")
    reqs = [f"{name}>={low}" for name, low in declared_minimums().items()]
    proc = subprocess.run([sys.executable, "-m", "pip", "download", "--quiet",
                           "--only-binary=:all:", "--python-version", "3.11", "--platform",
                           "manylinux2014_aarch64", "-d", str(tmp_path), *reqs],
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    wheels = sorted(p.name for p in tmp_path.glob("*.whl"))
    compiled = [w for w in wheels if "aarch64" in w]
    assert any(w.startswith("numpy-") for w in compiled)
    assert all(w.endswith("none-any.whl") or "aarch64" in w for w in wheels), wheels
