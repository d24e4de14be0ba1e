"""The SocketCAN tests on a kernel without CAN: boot one VM, run ``pytest -m socketcan`` inside.

Some kernels (containers, CI sandboxes) have no ``AF_CAN`` and no ``vcan`` module. A VM with a
stock Debian kernel has both, and virtme-ng boots this machine's own filesystem in one, so the
checkout and its virtualenv are there, unchanged (read-only; one folder is shared read-write
for pytest's temporary files and the JUnit report). One boot per test run: the wrapper
``tests/vm/run-in-vm.sh`` brings up ``vcan0`` and runs every test file marked ``socketcan`` —
the very files a developer with ``vcan0`` runs directly.

* ``vcan0`` exists here: skipped, ``tests/system/test_socketcan.py`` runs directly.
* no VM possible (no ``vng``, no ``qemu-system-x86_64``, no kernel image with ``vcan.ko``):
  skipped with the reason, except with ``CI=true``, where it fails: CI must prove the real bus.
* the VM does not boot, a test inside fails or is skipped, or the run exceeds its bound: fails.

``--disable-kvm`` always (on these machines a KVM guest hangs before the kernel prints: a
bounded probe, ``vng`` with KVM and a 100 s limit, printed nothing), so the CPU is emulated:
slow, and slower still when the host is busy, never a reason to fail by itself. How slow is
measured and printed (``omr-vm-summary:``, and in ``$OMR_VM_FIGURES`` for ``.ci/run``):
``tests/vm/speed.py`` timed here and in the VM (interpreted Python, and system calls, which
the emulation slows down more), and the headroom of every real-time run inside (overruns,
late emulator steps, CPU shares; :class:`tests.support.realbus.Pace`).

The emulated CPU is a Nehalem (``-cpu Nehalem``: x86-64-v2, no AVX) rather than virtme-ng's
``max``: qemu's TCG emulates AVX slowly, and glibc and numpy pick AVX code when the CPU offers
it (numpy's small-array operations ran about 3 times faster without). The guest kernel runs
with ``mitigations=off`` (see :data:`VM_KERNEL_ARGS`), and every socket's receive queue is
8 MiB (``tests/vm/run-in-vm.sh``), so that a stall does not make the kernel drop frames.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

from tests.support.realbus import HEADROOM_MARK
from tests.support.vcan import vcan0_missing
from tests.vm import speed

ROOT = Path(__file__).resolve().parents[2]
WRAPPER = ROOT / "tests" / "vm" / "run-in-vm.sh"
SPEED_PROBE = ROOT / "tests" / "vm" / "speed.py"
#: Bounds against a hang [s], not performance requirements (measured on a 2-core machine:
#: vcan0 up after 19-47 s, the whole leg 2-5 min when the host is quiet and 8.5 min at a load
#: average of 11; the bounds leave three times that).
BOOT_LIMIT_S = 240.0
TOTAL_LIMIT_S = 1800.0
VM_MEMORY = "1G"
VM_CPU = "Nehalem"
#: A throwaway VM running only this checkout's tests: no Spectre/Meltdown mitigations, whose
#: page-table switch on every system call is expensive to emulate (syscalls ~5x faster).
VM_KERNEL_ARGS = "mitigations=off"
#: The VM's own scratch folder (its tmpfs): pytest's temporary files, copied out at the end.
VM_SCRATCH = "/tmp/omr-vm"
BOOTED = "omr-vm: vcan0 up"
_MODULE_SUFFIXES = ("", ".xz", ".zst", ".gz")


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def vng() -> str | None:
    """virtme-ng's ``vng``: next to this interpreter (the project's venv), else on PATH."""
    local = Path(sys.executable).with_name("vng")
    return str(local) if local.exists() else shutil.which("vng")


def _version_key(path: Path) -> list[int]:
    return [int(x) for x in re.findall(r"\d+", path.name)]


def kernel_with_vcan() -> Path | None:
    """The newest readable ``/boot/vmlinuz-*`` whose modules include ``vcan.ko``."""
    for image in sorted(Path("/boot").glob("vmlinuz-*"), key=_version_key, reverse=True):
        version = image.name.removeprefix("vmlinuz-")
        module = Path("/lib/modules") / version / "kernel" / "drivers" / "net" / "can" / "vcan.ko"
        has_vcan = any(Path(f"{module}{s}").exists() for s in _MODULE_SUFFIXES)
        if has_vcan and os.access(image, os.R_OK):
            return image
    return None


def vm_missing() -> str | None:
    """Why no VM can be booted here, or None."""
    if vng() is None:
        return "virtme-ng is not installed (pip install virtme-ng; .ci/run does)"
    if shutil.which("qemu-system-x86_64") is None:
        return "qemu-system-x86_64 is not installed (apt-get install qemu-system-x86)"
    if kernel_with_vcan() is None:
        return ("no readable /boot/vmlinuz-* with vcan.ko in /lib/modules (apt-get install "
                "linux-image-amd64)")
    return None


def socketcan_files() -> list[str]:
    """Every test file with SocketCAN tests, relative to the checkout."""
    here = Path(__file__).name
    return sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests").rglob("test_*.py")
                  if p.name != here and "pytest.mark.socketcan" in p.read_text(encoding="utf-8"))


def test_socketcan_suite_in_vm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    here = vcan0_missing()
    if here is None:
        pytest.skip("vcan0 exists here: tests/system/test_socketcan.py runs directly")
    missing = vm_missing()
    if missing is not None:
        if in_ci():
            pytest.fail(f"CI=true needs the SocketCAN VM (this kernel: {here}), but {missing}")
        pytest.skip(f"no SocketCAN here ({here}) and no VM for it: {missing}")
    exe, kernel = vng(), kernel_with_vcan()
    assert exe is not None
    assert kernel is not None
    files = socketcan_files()
    assert files, "no test file is marked socketcan"
    junit = tmp_path / "junit.xml"
    inner = ["sh", str(WRAPPER), str(ROOT), VM_SCRATCH, str(tmp_path),
             sys.executable, "-m", "pytest", "-m", "socketcan", "-v", "--durations=0",
             "-p", "no:cacheprovider", "-p", "no:hypothesispytest",
             "--basetemp", f"{VM_SCRATCH}/basetemp", "--junitxml", f"{VM_SCRATCH}/junit.xml",
             *files]
    cmd = [exe, "--disable-kvm", "-m", VM_MEMORY, "--cpus", str(min(2, os.cpu_count() or 1)),
           f"--qemu-opts=-cpu {VM_CPU}", "--append", VM_KERNEL_ARGS,
           "--rwdir", str(tmp_path), "-r", str(kernel),
           "--exec", shlex.join(inner)]
    # vng runs virtme-run from PATH: the directory it is installed in comes first.
    env = dict(os.environ, PATH=f"{Path(exe).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    subprocess.run([sys.executable, "-m", "compileall", "-q", "omr_fw", "hil"], cwd=ROOT,
                   check=False, capture_output=True)    # the VM cannot write bytecode caches
    host_speed = host_speed_s()
    lines, booted_s, total_s, code = _run_streaming(cmd, env, capsys)
    figures = vm_figures(lines, host_speed, booted_s, total_s)
    figures["summary"] = describe(figures)
    with capsys.disabled():
        print(f"\n  {SUMMARY_MARK} {figures['summary']}", flush=True)
    write_figures(figures)
    tail = "\n".join(lines[-60:])
    assert booted_s is not None, f"the VM did not bring up vcan0 (vng exited {code}):\n{tail}"
    assert code == 0, f"the SocketCAN tests failed in the VM (exit {code}):\n{tail}"
    assert junit.exists(), f"the VM's pytest wrote no report:\n{tail}"
    root = ET.parse(junit).getroot()
    suite = root.find("testsuite") if root.tag == "testsuites" else root
    assert suite is not None
    counts = {k: int(suite.get(k, "0")) for k in ("tests", "failures", "errors", "skipped")}
    assert counts["tests"] > 0, f"no SocketCAN test ran in the VM:\n{tail}"
    assert counts["failures"] == counts["errors"] == counts["skipped"] == 0, \
        f"{counts} in the VM (a skip there means vcan0 did not work):\n{tail}"
    with capsys.disabled():
        print(f"\n  SocketCAN VM: {kernel.name}, {counts['tests']} tests passed; vcan0 up after "
              f"{booted_s:.0f} s, whole VM leg {total_s:.0f} s", flush=True)


#: Marks the VM leg's one-line summary in pytest's output (speed, headroom, times).
SUMMARY_MARK = "omr-vm-summary:"
#: With this variable set to a file name, the summary's figures are also written there as JSON
#: (``.ci/run`` prints them at its end).
FIGURES_ENV = "OMR_VM_FIGURES"


def host_speed_s() -> tuple[float, float] | None:
    """``tests/vm/speed.py``'s figures on this host, now [s]; None if the probe fails."""
    proc = subprocess.run([sys.executable, str(SPEED_PROBE)], capture_output=True, text=True,
                          check=False, timeout=120)
    found = speed.parse(proc.stdout.splitlines())
    return found[0] if found else None


def vm_figures(lines: list[str], host: tuple[float, float] | None, booted_s: float | None,
               total_s: float) -> dict[str, Any]:
    """The VM leg's figures: its speed against the host, each run's headroom, its times.

    ``slowdown`` is the VM's time for each speed probe over the host's, as [python, syscalls]
    pairs (before and after the tests in the VM: the host's load may change meanwhile);
    ``headroom`` lists the :class:`tests.support.realbus.Pace` figures of every real-time run
    inside.
    """
    vm = speed.parse(lines)
    headroom = [json.loads(line.split(HEADROOM_MARK, 1)[1]) for line in lines
                if HEADROOM_MARK in line]
    slowdown = [[round(v / h, 1) for v, h in zip(pair, host, strict=True)] for pair in vm] \
        if host else []
    return {"host_speed_s": host, "vm_speed_s": vm, "slowdown": slowdown,
            "headroom": headroom, "boot_s": booted_s, "total_s": round(total_s, 1)}


def describe(f: dict[str, Any]) -> str:
    """The figures as one line for a log."""
    slow = " and ".join(f"{p:g}x (system calls {c:g}x)" for p, c in f["slowdown"]) or "?"
    runs = "; ".join(f"{h['overrun_fraction']:.1%} of ticks overrun, emulator "
                     f"{h['emulator_late_fraction']:.1%} of steps late, firmware "
                     f"{h['firmware_cpu']:.0%} and emulator {h['emulator_cpu']:.0%} of a CPU"
                     + ("" if h.get("tracking_judged", True) else
                        f", path tracking not judged (emulator at {h['emulator_pace']:.0%} of "
                        "wall time)")
                     for h in f["headroom"]) or "no real-time run reported"
    boot = f"{f['boot_s']:.0f} s" if f["boot_s"] is not None else "never"
    return (f"VM slower than the host by {slow} (tests/vm/speed.py before and after the "
            f"tests); {runs}; vcan0 up after {boot}, VM leg {f['total_s']:.0f} s")


def write_figures(figures: dict[str, Any]) -> None:
    target = os.environ.get(FIGURES_ENV)
    if target:
        Path(target).write_text(json.dumps(figures) + "\n", encoding="utf-8")


def _run_streaming(cmd: list[str], env: dict[str, str], capsys: pytest.CaptureFixture[str]
                   ) -> tuple[list[str], float | None, float, int]:
    """Run the VM, echo its console past pytest's capture, and bound boot and total time.

    Returns (lines, seconds to vcan0 up or None, total seconds, exit code). A VM past a bound is
    killed with its whole process group (vng and qemu), never left running.
    """
    start = time.monotonic()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, errors="replace", env=env,
                            start_new_session=True)
    lines: list[str] = []
    q: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            q.put(line.rstrip("\n"))
        q.put(None)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    booted_s: float | None = None
    problem = ""
    finished = False
    try:
        while True:
            try:
                line = q.get(timeout=1.0)
            except queue.Empty:
                pass
            else:
                if line is None:
                    finished = True
                    break
                lines.append(line)
                with capsys.disabled():
                    print(f"  vm| {line}", flush=True)
                if booted_s is None and BOOTED in line:
                    booted_s = time.monotonic() - start
            elapsed = time.monotonic() - start
            if booted_s is None and elapsed > BOOT_LIMIT_S:
                problem = f"the VM did not boot within {BOOT_LIMIT_S:g} s"
                break
            if elapsed > TOTAL_LIMIT_S:
                problem = f"the VM leg did not finish within {TOTAL_LIMIT_S:g} s"
                break
    finally:
        if not finished and proc.poll() is None:      # a bound, or the test interrupted
            os.killpg(proc.pid, signal.SIGKILL)
        try:
            code = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:               # console closed, vng still there
            os.killpg(proc.pid, signal.SIGKILL)
            code = proc.wait()
            problem = problem or "vng did not exit within 60 s of closing its console"
        reader.join(timeout=10)
    if problem:
        pytest.fail(f"{problem}; killed it:\n" + "\n".join(lines[-60:]))
    return lines, booted_s, time.monotonic() - start, code


def test_the_vm_figures_come_from_its_console() -> None:
    """The speed probe's lines and each real-time run's headroom line, as the VM prints them,
    become the figures .ci/run prints (no VM needed: its console is given here)."""
    console = ["omr-vm: vcan0 up, kernel 6.1.0-58-amd64, 2 CPUs",
               f"{speed.MARK} 0.120000 s python, 0.046000 s syscalls",
               "  " + HEADROOM_MARK + ' {"overrun_fraction": 0.25, "emulator_late_fraction": '
               '0.5, "firmware_cpu": 0.4, "emulator_cpu": 0.6}',
               f"{speed.MARK} 0.240000 s python, 0.092000 s syscalls"]
    f = vm_figures(console, (0.012, 0.0023), 40.0, 300.04)
    assert f["slowdown"] == [[10.0, 20.0], [20.0, 40.0]]
    assert f["headroom"] == [{"overrun_fraction": 0.25, "emulator_late_fraction": 0.5,
                              "firmware_cpu": 0.4, "emulator_cpu": 0.6}]
    assert describe(f) == (
        "VM slower than the host by 10x (system calls 20x) and 20x (system calls 40x) "
        "(tests/vm/speed.py before and after the tests); 25.0% of ticks overrun, emulator "
        "50.0% of steps late, firmware 40% and emulator 60% of a CPU; vcan0 up after 40 s, "
        "VM leg 300 s")
    assert vm_figures(console[:1], None, None, 9.0)["slowdown"] == []
