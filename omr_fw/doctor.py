"""Pre-flight checks of the target: what goes wrong on a Raspberry Pi before ``omr-fw run``.

Each check is a function ``check_<name>(system, target) -> Result``: a status (ok, warn, fail, or
skip when it cannot apply, e.g. no bitrate to compare while the interface is missing), a one-line
finding and the fix, the exact command to run where there is one. Warnings are what the firmware
survives with more jitter or less margin; failures are what stops it (no interface, wrong
bitrate, bus-off, tables that do not match, a bus that cannot carry the rate).

The machine is reached only through :class:`System`: files under a root directory, commands
through an injected runner, resource limits, process capabilities and the CAN socket through
injected functions. The tests run every check against a fake machine (a directory tree and
canned ``ip -json`` output); on the robot ``System()`` is the real one.

A check reports the process it runs in: ``omr-fw doctor`` from a login shell sees the shell's
RLIMIT_RTPRIO, the service sees its unit's ``LimitRTPRIO=`` (``ExecStartPre=`` runs the doctor
under the unit's limits, which is why the unit calls it).
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import resource
import shutil
import socket
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omr_fw.config import BusConfig, Config, load_config, replace
from omr_fw.errors import ConfigError, OmrError, TablesError

OK, WARN, FAIL, SKIP = "ok", "warn", "fail", "skip"
#: Every status, mildest first.
STATUSES = (OK, SKIP, WARN, FAIL)

#: txqueuelen below this gets a warning [frames]; the kernel's default for CAN is 10.
WANT_TXQUEUELEN = 1000
#: restart-ms the deployment sets [ms]: automatic recovery from bus-off.
WANT_RESTART_MS = 100
#: restart-ms above this recovers too slowly for a 100 Hz loop to notice only a hiccup [ms].
MAX_RESTART_MS = 1000
#: SCHED_FIFO priority of the kernel's threaded interrupt handlers (the MCP2515's among them).
IRQ_THREAD_PRIORITY = 50
#: Priority the deployment recommends: below the IRQ threads, above everything else.
RECOMMENDED_PRIORITY = 40
#: Seconds a command may take before the doctor gives up on it.
COMMAND_TIMEOUT_S = 5.0
#: Capability bits of /proc/<pid>/status CapEff (linux/capability.h).
CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23
#: ARPHRD_CAN: /sys/class/net/<if>/type of every CAN interface, real or virtual.
ARPHRD_CAN = 280
#: Where Raspberry Pi firmware reads config.txt: bookworm, then bullseye and older.
CONFIG_TXT_PATHS = ("/boot/firmware/config.txt", "/boot/config.txt")
#: The overlay line of a typical MCP2515 HAT (16 MHz crystal, INT on GPIO 25).
OVERLAY_LINE = "dtoverlay=mcp2515-can0,oscillator=16000000,interrupt=25"
#: vcgencmd get_throttled bits: now (0..3) and since boot (16..19).
THROTTLE_BITS = ((0, "under-voltage"), (1, "ARM frequency capped"), (2, "throttled"),
                 (3, "soft temperature limit"))


@dataclass(frozen=True)
class CommandResult:
    """What a command did: exit code (127 = not installed, 124 = timed out) and its output."""

    returncode: int
    stdout: str
    stderr: str


Runner = Callable[[Sequence[str]], CommandResult]
#: Opens a raw CAN socket, bound to the channel when one is given; returns the error or None.
SocketProbe = Callable[[str | None], OSError | None]


def run_command(argv: Sequence[str]) -> CommandResult:
    """Run ``argv`` with a timeout, C locale and captured output; never raises."""
    exe = shutil.which(argv[0])
    if exe is None:
        return CommandResult(127, "", f"{argv[0]}: command not found")
    env = {**os.environ, "LC_ALL": "C"}
    try:
        done = subprocess.run(  # noqa: S603 (fixed argv built by the checks, no shell)
            [exe, *argv[1:]], capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S,
            check=False, env=env)
    except subprocess.TimeoutExpired:
        return CommandResult(124, "", f"{argv[0]}: no answer within {COMMAND_TIMEOUT_S:g} s")
    except OSError as exc:
        return CommandResult(126, "", f"{argv[0]}: {exc.strerror or exc}")
    return CommandResult(done.returncode, done.stdout, done.stderr)


def probe_can_socket(channel: str | None) -> OSError | None:
    """Open (and bind, given a channel) a raw CAN socket as python-can's socketcan does."""
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return OSError(errno.EAFNOSUPPORT, "this Python has no AF_CAN")
    try:
        with socket.socket(family, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            if channel is not None:
                sock.bind((channel,))
    except OSError as exc:
        return exc
    return None


def _read_write_access(path: Path) -> bool:
    return os.access(path, os.R_OK | os.W_OK)


@dataclass(frozen=True)
class CanLink:
    """The facts about one interface that the checks use, from ``ip -details -statistics -json``.

    ``kind`` is the link kind (``can`` for a controller, ``vcan``, or "" when the driver reports
    none, as slcan's); counters are None when the kernel did not report them.
    """

    name: str
    flags: tuple[str, ...]
    operstate: str
    link_type: str
    kind: str
    txqlen: int | None
    state: str | None
    restart_ms: int | None
    bitrate: int | None
    clock_hz: int | None
    berr_tx: int
    berr_rx: int
    restarts: int
    bus_off: int
    bus_error: int
    rx_over_errors: int
    parent: str

    @property
    def up(self) -> bool:
        """Administratively up (``ip link set ... up``)."""
        return "UP" in self.flags


def _int(value: Any) -> int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, str) and value.isdigit():
        return int(value)
    return None


def parse_ip_link(text: str, channel: str) -> CanLink:
    """The entry for ``channel`` in ``ip -details -statistics -json link show`` output.

    Raises ``ValueError`` when the text is not that JSON or has no entry for ``channel``.
    """
    data = json.loads(text)
    entries = data if isinstance(data, list) else [data]
    found = [e for e in entries if isinstance(e, dict) and e.get("ifname") == channel]
    if not found:
        raise ValueError(f"no entry for {channel}")
    e = found[0]
    info = e.get("linkinfo") or {}
    d = info.get("info_data") or {}
    berr = d.get("berr_counter") or {}
    xs = info.get("info_xstats") or {}
    rx = (e.get("stats64") or e.get("stats") or {}).get("rx") or {}
    parent = "/".join(str(e[k]) for k in ("parentbus", "parentdev") if e.get(k))
    return CanLink(
        name=channel, flags=tuple(str(f) for f in e.get("flags") or ()),
        operstate=str(e.get("operstate", "UNKNOWN")), link_type=str(e.get("link_type", "")),
        kind=str(info.get("info_kind", "")), txqlen=_int(e.get("txqlen")),
        state=d.get("state"), restart_ms=_int(d.get("restart_ms")),
        bitrate=_int((d.get("bittiming") or {}).get("bitrate")), clock_hz=_int(d.get("clock")),
        berr_tx=_int(berr.get("tx")) or 0, berr_rx=_int(berr.get("rx")) or 0,
        restarts=_int(xs.get("restarts")) or 0, bus_off=_int(xs.get("bus_off")) or 0,
        bus_error=_int(xs.get("bus_error")) or 0,
        rx_over_errors=_int(rx.get("over_errors")) or 0, parent=parent)


@dataclass(frozen=True)
class LinkQuery:
    """An interface as ``ip`` reports it, or why it could not: missing, or ``ip`` failed."""

    link: CanLink | None
    missing: bool = False
    error: str = ""


class System:
    """The machine the checks look at: files under ``root``, commands, limits, CAN sockets.

    ``root`` prefixes every system path (``/sys/...``, ``/proc/...``, ``/boot/...``), so a test
    builds a fake machine in a directory. User files (config, tables) are read as given.
    """

    def __init__(self, root: str | Path = "/", runner: Runner = run_command,
                 getrlimit: Callable[[int], tuple[int, int]] = resource.getrlimit,
                 can_socket: SocketProbe = probe_can_socket,
                 access: Callable[[Path], bool] = _read_write_access) -> None:
        """Inject every way to the machine; the defaults are the real one."""
        self.root = Path(root)
        self._runner = runner
        self._getrlimit = getrlimit
        self.can_socket = can_socket
        self._access = access
        self._links: dict[str, LinkQuery] = {}

    def path(self, system_path: str) -> Path:
        """Where ``system_path`` (absolute, e.g. ``/sys/class/net``) is on this machine."""
        return self.root / system_path.lstrip("/")

    def read_text(self, system_path: str) -> str | None:
        """Contents of a system file, or None when it cannot be read."""
        try:
            return self.path(system_path).read_text(encoding="utf-8", errors="replace")
        except OSError:
            return None

    def glob(self, pattern: str) -> list[Path]:
        """System paths matching ``pattern`` (relative to the root), sorted."""
        return sorted(self.root.glob(pattern.lstrip("/")))

    def access(self, system_path: str) -> bool:
        """Whether this process may read and write ``system_path`` (a device node)."""
        return self._access(self.path(system_path))

    def run(self, argv: Sequence[str]) -> CommandResult:
        """Run a command through the injected runner."""
        return self._runner(argv)

    def rlimit(self, which: int) -> tuple[int, int]:
        """(soft, hard) of a resource limit; ``resource.RLIM_INFINITY`` = unlimited."""
        return self._getrlimit(which)

    def capabilities(self) -> int:
        """Effective capability mask of this process (CapEff of /proc/self/status), 0 if unknown."""
        text = self.read_text("/proc/self/status") or ""
        m = re.search(r"^CapEff:\s*([0-9a-fA-F]+)\s*$", text, re.MULTILINE)
        return int(m.group(1), 16) if m else 0

    def has_capability(self, bit: int) -> bool:
        """Whether capability ``bit`` (e.g. :data:`CAP_SYS_NICE`) is effective."""
        return bool(self.capabilities() >> bit & 1)

    def link(self, channel: str) -> LinkQuery:
        """``ip -details -statistics -json link show CHANNEL``, asked once per channel."""
        if channel not in self._links:
            self._links[channel] = self._query_link(channel)
        return self._links[channel]

    def _query_link(self, channel: str) -> LinkQuery:
        res = self.run(["ip", "-details", "-statistics", "-json", "link", "show", channel])
        if res.returncode == 127:
            return LinkQuery(None, error="ip (iproute2) is not installed")
        if res.returncode != 0:
            msg = (res.stderr or res.stdout).strip() or f"ip exited with {res.returncode}"
            return LinkQuery(None, missing="does not exist" in msg, error=msg)
        try:
            return LinkQuery(parse_ip_link(res.stdout, channel))
        except (ValueError, TypeError, AttributeError) as exc:
            return LinkQuery(None, error=f"cannot read ip's JSON output ({exc})")

    def can_interfaces(self) -> list[str]:
        """Names of every CAN interface (ARPHRD_CAN) in /sys/class/net."""
        return [p.parent.name for p in self.glob("/sys/class/net/*/type")
                if p.is_file() and p.read_text(errors="replace").strip() == str(ARPHRD_CAN)]


@dataclass(frozen=True)
class Target:
    """What the machine is checked against: the channel, the configuration, the files.

    ``cfg`` is None when the configuration did not load (``config_error`` says why); checks
    that need it are skipped then.
    """

    channel: str
    interface: str
    cfg: Config | None
    tables_path: Path
    config_path: str | None = None
    config_error: str = ""
    dbc_path: str | None = None

    @property
    def config_name(self) -> str:
        """The config file as the user named it, for fixes (``robot.toml`` when none)."""
        return self.config_path or "robot.toml"

    @property
    def bitrate(self) -> int:
        """The configured bitrate [bit/s], the schema default when the config did not load."""
        return self.cfg.bus.bitrate if self.cfg is not None else BusConfig().bitrate

    @property
    def socketcan(self) -> bool:
        """Whether the channel is a SocketCAN interface (not a serial port, not virtual)."""
        return self.interface in ("", "socketcan") and not self.channel.startswith("/dev/")


def make_target(config_path: str | None, overrides: Sequence[str], channel: str | None,
                tables_path: str | None, dbc_path: str | None = None) -> Target:
    """Load the configuration (a failure becomes ``config_error``) and resolve the defaults."""
    from omr_fw.tables import default_tables_path  # noqa: PLC0415 (owned elsewhere, lazily)

    cfg: Config | None
    error = ""
    try:
        cfg = load_config(config_path, list(overrides))
    except ConfigError as exc:
        cfg, error = None, str(exc)
    bus = cfg.bus if cfg is not None else BusConfig()
    return Target(channel=channel or bus.channel, interface=bus.interface, cfg=cfg,
                  tables_path=Path(tables_path) if tables_path else default_tables_path(),
                  config_path=config_path, config_error=error, dbc_path=dbc_path)


@dataclass(frozen=True)
class Result:
    """What one check found: a status, a one-line finding, and the fix ("" = nothing to do)."""

    status: str
    finding: str
    fix: str = ""


@dataclass(frozen=True)
class CheckResult:
    """A named :class:`Result`, as the report lists it."""

    name: str
    status: str
    finding: str
    fix: str

    def as_dict(self) -> dict[str, str]:
        """JSON-ready form."""
        return {"name": self.name, "status": self.status, "finding": self.finding,
                "fix": self.fix}


Check = Callable[[System, Target], Result]


# -- helpers -------------------------------------------------------------------------------------

def _up_command(target: Target, kind: str) -> str:
    ch = target.channel
    if kind == "vcan":
        return f"sudo ip link set {ch} up"
    return (f"sudo ip link set {ch} up type can bitrate {target.bitrate} "
            f"restart-ms {WANT_RESTART_MS}")


def _reconfigure_command(target: Target, settings: str) -> str:
    ch = target.channel
    # The kernel refuses bit timing and restart-ms changes while the link is up (EBUSY).
    return (f"sudo ip link set {ch} down && sudo ip link set {ch} type can {settings} && "
            f"sudo ip link set {ch} up")


def _link(system: System, target: Target, need_up: bool = True) -> CanLink | Result:
    """The target's link, or the skip result a link-dependent check returns without one."""
    if not target.socketcan:
        return Result(SKIP, f"not a SocketCAN interface ({target.interface or 'socketcan'} "
                            f"{target.channel})")
    q = system.link(target.channel)
    if q.link is None:
        return Result(SKIP, f"not checked: {target.channel} is not available (see can-link)")
    if need_up and not q.link.up:
        return Result(SKIP, f"not checked: {target.channel} is down (see can-link)")
    return q.link


def _limit_text(value: int) -> str:
    return "unlimited" if value == resource.RLIM_INFINITY or value < 0 else str(value)


def _unlimited_or_at_least(value: int, need: int) -> bool:
    return value == resource.RLIM_INFINITY or value < 0 or value >= need


def _parse_cpu_list(text: str) -> set[int]:
    """``0-3,5`` -> {0, 1, 2, 3, 5} (the format of /sys/devices/system/cpu/online)."""
    cpus: set[int] = set()
    for part in text.strip().split(","):
        if not part:
            continue
        lo, _, hi = part.partition("-")
        cpus.update(range(int(lo), int(hi or lo) + 1))
    return cpus


# -- configuration and CAN link ------------------------------------------------------------------

def check_config_file(_system: System, target: Target) -> Result:
    """The configuration loads and has no cross-field contradiction (DBC cycle times, bus load)."""
    from omr_fw.config_check import ERROR, problems  # noqa: PLC0415 (pulls in the DBC)

    where = target.config_path or "defaults"
    fix = f"omr-fw config check {target.config_name}"
    if target.cfg is None:
        return Result(FAIL, f"the configuration does not load: {target.config_error}", fix)
    try:
        found = problems(target.cfg, target_dbc(target))
    except OmrError:
        return Result(WARN, f"{where}: loads, but cross-checks need the DBC (see dbc)")
    if found:
        errors = [p for p in found if p.severity == ERROR]
        first = (errors or found)[0]
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        return Result(FAIL if errors else WARN, f"{first.reason}, {where}: {first.key}{more}",
                      fix)
    if target.config_path is None:
        return Result(OK, "no --config: the paper's defaults (give the robot's file with "
                          "--config)")
    return Result(OK, f"{where}: valid")


def _missing_interface(system: System, target: Target) -> Result:
    ch = target.channel
    others = [n for n in system.can_interfaces() if n != ch]
    here = (f"; CAN interfaces here: {', '.join(others)} (pass one with --bus)" if others
            else "; no CAN interface on this machine")
    vcan = ch if ch.startswith("vcan") else "vcan0"
    vcan_fix = (f"sudo modprobe vcan && sudo ip link add dev {vcan} type vcan && "
                f"sudo ip link set {vcan} up")
    if ch.startswith("vcan"):
        return Result(FAIL, f"{ch} does not exist{here}", vcan_fix)
    cfg_txt = next((p for p in CONFIG_TXT_PATHS if system.path(p).is_file()), None)
    if cfg_txt is None:
        return Result(FAIL, f"{ch} does not exist{here}; no {CONFIG_TXT_PATHS[0]}, so this is "
                            "not a Raspberry Pi with a CAN HAT (a virtual bus tests without "
                            "hardware)", f"{vcan_fix}  # then use --bus {vcan}")
    text = system.read_text(cfg_txt) or ""
    overlay = next((line.strip() for line in text.splitlines()
                    if re.match(r"\s*dtoverlay\s*=\s*mcp251", line)), None)
    if overlay:
        return Result(FAIL, f"{ch} does not exist although {cfg_txt} has `{overlay}`: the "
                            "MCP2515 did not probe (oscillator= or interrupt= not those of the "
                            "HAT, SPI wiring, or no reboot since the edit)",
                      "dmesg | grep -i -e mcp251x -e spi")
    return Result(FAIL, f"{ch} does not exist and {cfg_txt} loads no MCP2515 overlay{here}",
                  f"echo '{OVERLAY_LINE}' | sudo tee -a {cfg_txt} && sudo reboot  "
                  "# oscillator= and interrupt= as on your HAT (deploy/config.txt.snippet)")


def check_can_link(system: System, target: Target) -> Result:
    """The interface exists, is a CAN interface and is up."""
    ch = target.channel
    if not target.socketcan:
        if target.interface == "virtual":
            return Result(SKIP, "python-can virtual bus: no interface to check")
        return Result(SKIP, f"not a SocketCAN interface ({target.interface or 'socketcan'} "
                            f"{ch}; see can-socket)")
    q = system.link(ch)
    if q.link is None:
        if q.missing:
            return _missing_interface(system, target)
        fix = "sudo apt install iproute2" if "not installed" in q.error else ""
        return Result(FAIL, f"cannot query {ch}: {q.error}", fix)
    link = q.link
    if link.link_type != "can":
        return Result(FAIL, f"{ch} is not a CAN interface (link type {link.link_type or '?'})",
                      "ip -brief link show type can  # lists the CAN interfaces; pass one "
                      "with --bus")
    if not link.up:
        return Result(FAIL, f"{ch} exists but is down (at boot: deploy/80-can0.network)",
                      _up_command(target, link.kind))
    what = f"{link.kind or 'CAN'} interface" + (f" on {link.parent}" if link.parent else "")
    return Result(OK, f"{ch} is up: {what}, operstate {link.operstate}")


def check_bitrate(system: System, target: Target) -> Result:
    """The interface's bitrate is the config's ``[bus] bitrate`` (every node must agree)."""
    link = _link(system, target, need_up=False)
    if isinstance(link, Result):
        return link
    if link.kind == "vcan":
        return Result(OK, "virtual CAN: no bitrate")
    if link.kind != "can":
        return Result(SKIP, f"{link.name} reports no bit timing (link kind "
                            f"{link.kind or 'none'})")
    if target.cfg is None:
        return Result(SKIP, "not checked: the configuration did not load (see config)")
    want = target.cfg.bus.bitrate
    fix = _reconfigure_command(target, f"bitrate {want} restart-ms {WANT_RESTART_MS}")
    if link.bitrate is None:
        return Result(FAIL, f"{link.name} has no bit timing (never configured)", fix)
    if link.bitrate != want:
        return Result(FAIL, f"{link.name} runs at {link.bitrate} bit/s, [bus] bitrate is {want} "
                            f"({target.config_path or 'defaults'}); if the motors run at "
                            f"{link.bitrate}, change the config instead (and BitRate= in "
                            "80-can0.network)", fix)
    clock = f", controller clock {link.clock_hz / 1e6:g} MHz" if link.clock_hz else ""
    return Result(OK, f"{link.bitrate} bit/s as [bus] bitrate{clock}")


def check_txqueuelen(system: System, target: Target) -> Result:
    """The transmit queue holds a tick's burst (want >= :data:`WANT_TXQUEUELEN`)."""
    link = _link(system, target, need_up=False)
    if isinstance(link, Result):
        return link
    if link.kind == "vcan":
        return Result(OK, f"virtual CAN: frames are not queued (txqueuelen {link.txqlen})")
    if link.txqlen is None:
        return Result(SKIP, f"{link.name} reports no txqueuelen")
    if link.txqlen < WANT_TXQUEUELEN:
        return Result(WARN, f"txqueuelen {link.txqlen} (want >= {WANT_TXQUEUELEN}): the "
                            "controller takes one frame at a time (MCP2515), a tick's burst "
                            "waits in this queue, and when it is full send fails with ENOBUFS "
                            "(at boot: deploy/80-can0.link)",
                      f"sudo ip link set {link.name} txqueuelen {WANT_TXQUEUELEN}")
    return Result(OK, f"txqueuelen {link.txqlen}")


def check_restart_ms(system: System, target: Target) -> Result:
    """restart-ms > 0: the controller recovers from bus-off by itself."""
    link = _link(system, target, need_up=False)
    if isinstance(link, Result):
        return link
    if link.kind != "can":
        return Result(OK if link.kind == "vcan" else SKIP,
                      f"{link.kind or 'this'} interface has no bus-off")
    ms = link.restart_ms or 0
    fix = _reconfigure_command(target, f"restart-ms {WANT_RESTART_MS}")
    if ms == 0:
        return Result(WARN, "restart-ms 0: after a bus-off the controller stays off until "
                            "restarted by hand, and the robot loses its motors (at boot: "
                            "RestartSec= in deploy/80-can0.network)", fix)
    if ms > MAX_RESTART_MS:
        return Result(WARN, f"restart-ms {ms}: recovery from bus-off takes over "
                            f"{MAX_RESTART_MS} ms", fix)
    return Result(OK, f"restart-ms {ms}: automatic recovery from bus-off")


def check_bus_state(system: System, target: Target) -> Result:
    """Controller state, error counters and bus-off/overrun history since the link came up."""
    link = _link(system, target)
    if isinstance(link, Result):
        return link
    if link.kind != "can":
        return Result(OK if link.kind == "vcan" else SKIP,
                      f"{link.kind or 'this'} interface has no controller state")
    state = link.state or "UNKNOWN"
    counters = (f"berr-counter tx {link.berr_tx} rx {link.berr_rx}, bus-off {link.bus_off}, "
                f"restarts {link.restarts}, bus errors {link.bus_error}")
    watch = f"watch -n 1 ip -details -statistics link show {link.name}"
    wiring = (f"check CAN_H/CAN_L wiring, 120 Ω termination at both ends (about 60 Ω between "
              f"CAN_H and CAN_L, power off), and that every node runs at {link.bitrate} bit/s "
              "with the HAT's real crystal in oscillator=")
    if state == "BUS-OFF":
        fix = (f"sudo ip link set {link.name} type can restart" if not link.restart_ms
               else f"{watch}  # restarts by itself every {link.restart_ms} ms")
        return Result(FAIL, f"BUS-OFF ({counters}): the controller has stopped sending; "
                            f"{wiring}", fix)
    if state in ("ERROR-PASSIVE", "ERROR-WARNING"):
        if link.berr_tx >= 96 and link.berr_rx < 8:
            why = ("transmit errors and no receive errors: nobody acknowledges the frames — are "
                   "the motor controllers powered and on this bus?")
        else:
            why = f"errors on the bus; {wiring}"
        return Result(WARN, f"{state} ({counters}): {why}", watch)
    if state != "ERROR-ACTIVE":
        return Result(WARN, f"state {state} ({counters})", watch)
    history = []
    if link.bus_off:
        history.append(f"{link.bus_off} bus-off events since the link came up ({wiring})")
    if link.rx_over_errors:
        history.append(f"{link.rx_over_errors} receive overruns: frames lost because the "
                       "MCP2515 holds only 2 received frames (keep runtime.realtime_priority "
                       f"below the IRQ threads' {IRQ_THREAD_PRIORITY}, lower the bus load)")
    if history:
        return Result(WARN, f"ERROR-ACTIVE, but {'; '.join(history)} [{counters}]", watch)
    return Result(OK, f"ERROR-ACTIVE ({counters})")


def check_can_socket(system: System, target: Target) -> Result:
    """The user can open the bus: a raw CAN socket, or read/write access to a serial adapter.

    SocketCAN raw sockets need no group membership and no CAP_NET_RAW (unlike packet sockets);
    only configuring the link needs CAP_NET_ADMIN. Serial adapters (slcan) are device nodes of
    group ``dialout``.
    """
    ch = target.channel
    if target.interface == "virtual":
        return Result(SKIP, "python-can virtual bus: nothing to open")
    if ch.startswith("/dev/"):
        if not system.path(ch).exists():
            return Result(FAIL, f"{ch} does not exist (adapter unplugged, or another name)",
                          "ls -l /dev/serial/by-id/")
        if not system.access(ch):
            return Result(FAIL, f"no read/write access to {ch} (serial devices belong to group "
                                "dialout)", "sudo usermod -aG dialout $USER  # then log in again")
        return Result(OK, f"{ch} is readable and writable")
    if not target.socketcan:
        return Result(SKIP, f"interface {target.interface}: opened by its own driver")
    bind = ch if system.link(ch).link is not None else None
    err = system.can_socket(bind)
    if err is None:
        where = f"bound to {ch}" if bind else f"(not bound: no {ch})"
        return Result(OK, f"a raw CAN socket {where} opens: SocketCAN needs no group or "
                          "CAP_NET_RAW to send and receive; only configuring the link "
                          "(up/down, bitrate, txqueuelen) needs CAP_NET_ADMIN (sudo, or "
                          "systemd-networkd at boot)")
    code = err.errno
    if code == errno.EAFNOSUPPORT:
        return Result(FAIL, "the kernel refuses AF_CAN sockets: no CAN support loaded, CAN not "
                            "available in this network namespace, or a unit's "
                            "RestrictAddressFamilies= without AF_CAN",
                      "sudo modprobe can && sudo modprobe can_raw")
    if code == errno.EPROTONOSUPPORT:
        return Result(FAIL, "no CAN_RAW protocol (module can_raw not loaded)",
                      "sudo modprobe can_raw")
    if code in (errno.EPERM, errno.EACCES):
        return Result(FAIL, f"a security policy blocks AF_CAN sockets ({err.strerror or err})",
                      "systemctl show omr-fw -p RestrictAddressFamilies  # must include AF_CAN")
    return Result(FAIL, f"a raw CAN socket on {ch} fails: {err.strerror or err}",
                  f"ip -details link show {ch}")


# -- real-time limits and the CPU ----------------------------------------------------------------

def _limits_fix(line: str, unit_setting: str) -> str:
    return (f"echo \"$USER - {line}\" | sudo tee -a /etc/security/limits.d/90-omr-fw.conf  "
            f"# then log in again; the service has {unit_setting} in omr-fw.service")


def check_rt_priority(system: System, target: Target) -> Result:
    """``runtime.realtime_priority`` is allowed (RLIMIT_RTPRIO or CAP_SYS_NICE) and sensible."""
    if target.cfg is None:
        return Result(SKIP, "not checked: the configuration did not load (see config)")
    prio = target.cfg.runtime.realtime_priority
    if prio == 0:
        return Result(OK, "runtime.realtime_priority = 0: normal scheduling (SCHED_FIFO "
                          f"{RECOMMENDED_PRIORITY} cuts loop jitter)")
    soft, _hard = system.rlimit(resource.RLIMIT_RTPRIO)
    if system.has_capability(CAP_SYS_NICE):
        allowed = "CAP_SYS_NICE"
    elif _unlimited_or_at_least(soft, prio):
        allowed = f"RLIMIT_RTPRIO {_limit_text(soft)}"
    else:
        return Result(WARN, f"SCHED_FIFO {prio} (runtime.realtime_priority) is not allowed here: "
                            f"RLIMIT_RTPRIO is {_limit_text(soft)} and no CAP_SYS_NICE, so the "
                            "loop runs with normal scheduling and more jitter (this is the limit "
                            "of the process running doctor)",
                      _limits_fix(f"rtprio {prio}", f"LimitRTPRIO={prio}"))
    if prio >= IRQ_THREAD_PRIORITY:
        return Result(WARN, f"SCHED_FIFO {prio} is allowed ({allowed}) but not below the kernel's "
                            f"IRQ threads ({IRQ_THREAD_PRIORITY}): a long tick delays the CAN "
                            "interrupt and the MCP2515 overruns",
                      f"set runtime.realtime_priority = {RECOMMENDED_PRIORITY} in "
                      f"{target.config_name}")
    return Result(OK, f"SCHED_FIFO {prio} allowed ({allowed})")


def check_memlock(system: System, target: Target) -> Result:
    """``runtime.mlockall`` can lock everything (RLIMIT_MEMLOCK unlimited or CAP_IPC_LOCK)."""
    if target.cfg is None:
        return Result(SKIP, "not checked: the configuration did not load (see config)")
    if not target.cfg.runtime.mlockall:
        return Result(OK, "runtime.mlockall = false: memory is not locked (a page fault can "
                          "stall a tick)")
    soft, _hard = system.rlimit(resource.RLIMIT_MEMLOCK)
    if system.has_capability(CAP_IPC_LOCK):
        return Result(OK, "mlockall allowed (CAP_IPC_LOCK)")
    if soft == resource.RLIM_INFINITY or soft < 0:
        return Result(OK, "mlockall allowed (RLIMIT_MEMLOCK unlimited)")
    return Result(WARN, f"runtime.mlockall = true but RLIMIT_MEMLOCK is {soft / 2**20:g} MiB and "
                        "no CAP_IPC_LOCK: mlockall(MCL_CURRENT | MCL_FUTURE) fails at start-up "
                        "(the loop runs unlocked) or later allocations fail",
                  _limits_fix("memlock unlimited", "LimitMEMLOCK=infinity"))


def check_cpu_governor(system: System, _target: Target) -> Result:
    """Every CPU's cpufreq governor is ``performance`` (no clock ramps under the loop)."""
    files = system.glob("/sys/devices/system/cpu/cpu[0-9]*/cpufreq/scaling_governor")
    if not files:
        return Result(OK, "no cpufreq scaling_governor: the CPU clock is not scaled here")
    governors = {p.parent.parent.name: p.read_text(errors="replace").strip() for p in files}
    slow = {cpu: g for cpu, g in governors.items() if g != "performance"}
    if not slow:
        return Result(OK, f"performance on {', '.join(governors)}")
    kinds = ", ".join(sorted(set(slow.values())))
    return Result(WARN, f"governor {kinds} on {', '.join(slow)}: the clock drops when idle and "
                        "ramps up under load, which adds jitter to the loop (omr-fw.service "
                        "sets performance at each start)",
                  "echo performance | sudo tee /sys/devices/system/cpu/cpu*/cpufreq/"
                  "scaling_governor")


def check_cpu_affinity(system: System, target: Target) -> Result:
    """``runtime.cpu_affinity`` names online CPUs only."""
    if target.cfg is None:
        return Result(SKIP, "not checked: the configuration did not load (see config)")
    want = target.cfg.runtime.cpu_affinity
    text = (system.read_text("/sys/devices/system/cpu/online") or "").strip()
    if not want:
        online = f" ({text} online)" if text else ""
        return Result(OK, f"runtime.cpu_affinity = []: the loop may run on any CPU{online}")
    try:
        online_cpus = _parse_cpu_list(text)
    except ValueError:
        online_cpus = set()
    if not online_cpus:
        return Result(SKIP, "cannot read /sys/devices/system/cpu/online")
    missing = sorted(c for c in want if c not in online_cpus)
    if missing:
        return Result(WARN, f"runtime.cpu_affinity {list(want)} names CPU "
                            f"{', '.join(map(str, missing))}, but only {text} are online: "
                            "pinning fails and the loop runs on any CPU",
                      f"set runtime.cpu_affinity to CPUs in {text} in {target.config_name}")
    return Result(OK, f"loop pinned to CPU {', '.join(map(str, want))} ({text} online)")


def check_throttling(system: System, _target: Target) -> Result:
    """No under-voltage or thermal throttling now or since boot (``vcgencmd get_throttled``)."""
    res = system.run(["vcgencmd", "get_throttled"])
    if res.returncode == 127:
        return Result(SKIP, "no vcgencmd: not a Raspberry Pi")
    m = re.search(r"throttled=(0x[0-9a-fA-F]+)", res.stdout)
    if res.returncode != 0 or m is None:
        why = (res.stderr or res.stdout).strip() or f"exit {res.returncode}"
        return Result(SKIP, f"vcgencmd get_throttled failed ({why}; it needs group video)")
    value = int(m.group(1), 16)
    now = [name for bit, name in THROTTLE_BITS if value >> bit & 1]
    past = [name for bit, name in THROTTLE_BITS if value >> (bit + 16) & 1]
    if not now and not past:
        return Result(OK, f"no under-voltage or throttling since boot (throttled={m.group(1)})")
    advice = []
    if "under-voltage" in now + past:
        advice.append("under-voltage resets the CAN HAT and corrupts SD cards: give the Pi its "
                      "own 5 V supply, not the motors'")
    if set(now + past) - {"under-voltage"}:
        advice.append("throttling slows the loop: cool the CPU")
    when = f"now: {', '.join(now)}" if now else f"since boot: {', '.join(past)}"
    return Result(WARN, f"{when} (throttled={m.group(1)}); {'; '.join(advice)}",
                  "vcgencmd get_throttled  # 0x0 after a reboot once fixed")


# -- files: DBC, tables, and the bus they load ---------------------------------------------------

def target_dbc(target: Target) -> Any:
    """The DBC the firmware would run with: ``[bus] dbc`` checked, else the shipped one.

    ``target.dbc_path`` (tests) loads that file as it is.
    """
    from omr_fw.protocol.dbc import load_dbc, load_dbc_for  # noqa: PLC0415 (cantools is slow)

    if target.dbc_path is not None:
        return load_dbc(target.dbc_path)
    return load_dbc_for(target.cfg.bus if target.cfg is not None else BusConfig())


def _dbc_sha256(target: Target) -> str | None:
    """The hash of the DBC in use, None when it does not load (check_dbc reports that)."""
    from omr_fw.protocol.dbc import dbc_sha256_of  # noqa: PLC0415 (cantools is slow)

    try:
        return dbc_sha256_of(target_dbc(target))
    except OmrError:
        return None


def check_dbc(_system: System, target: Target) -> Result:
    """The DBC is the shipped one or the one the config names (hash), and its invariants hold."""
    from omr_fw.protocol.dbc import (  # noqa: PLC0415 (cantools is slow to import)
        SUPPORTED_DBC_VERSION,
        dbc_identity_of,
        dbc_version,
    )

    try:
        db = target_dbc(target)
    except OmrError as exc:
        return Result(FAIL, f"{exc.what} ({exc.where})",
                      "sudo deploy/install.sh  # reinstall omr-fw: the DBC ships inside it")
    ident = dbc_identity_of(db)
    return Result(OK, f"OmrDbcVersion {dbc_version(db)}, the version this firmware speaks "
                      f"({SUPPORTED_DBC_VERSION}); {len(db.messages)} messages"
                      + (f"; {ident.describe()}" if ident else ""))


def check_tables(_system: System, target: Target) -> Result:
    """The baked tables read, verify, match the configuration and fit the wheel-speed limit."""
    from omr_fw.config_check import tables_problems  # noqa: PLC0415 (pulls in the DBC)
    from omr_fw.table_checks import check_tables_plausible  # noqa: PLC0415 (lazily)
    from omr_fw.tables import (  # noqa: PLC0415 (lazily)
        check_tables_dbc,
        check_tables_match,
        read_tables,
    )

    if target.cfg is None:
        return Result(SKIP, "not checked: the configuration did not load (see config)")
    path = target.tables_path
    cfg_arg = f" --config {target.config_name}"
    bake = (f"omr-fw bake-tables{cfg_arg} -o tables.omrt  # on the workstation, then: "
            f"scp tables.omrt <robot>: && ssh <robot> sudo install -m 0644 tables.omrt {path}")
    if not path.exists():
        return Result(FAIL, f"no tables file at {path}", bake)
    try:
        tables = read_tables(path)
        check_tables_match(tables, target.cfg, str(path))
        check_tables_plausible(tables, target.cfg, str(path))
        check_tables_dbc(tables, _dbc_sha256(target), str(path))
    except TablesError as exc:
        return Result(FAIL, f"{exc.what} ({exc.where})", bake)
    found = tables_problems(target.cfg, tables)
    if found:
        return Result(FAIL, f"{found[0].reason}, {target.config_path or 'defaults'}: "
                            f"{found[0].key}", bake)
    need = float(tables.header.get("max_wheel_speed_rad_s", 0.0))
    limit = target.cfg.limits.wheel_speed_limit_rad_s
    return Result(OK, f"{path}: {tables.n_rows} rows at {tables.rate_hz:g} Hz, max wheel speed "
                      f"{need:.2f} rad/s (limit {limit:g}), matches the configuration")


def check_bus_load(system: System, target: Target) -> Result:
    """The loop rate's frames fit the interface's real bitrate (the limits of ``config check``).

    :func:`~omr_fw.config_check.bus_load_problems` judges it, at the link's bitrate when the
    interface reports one.
    """
    from omr_fw.config_check import (  # noqa: PLC0415 (pulls in the DBC)
        BUS_LOAD_WARN_FRACTION,
        ERROR,
        bus_load_problems,
    )
    from omr_fw.protocol.busload import bus_load, max_rate_hz, motor_traffic  # noqa: PLC0415

    if target.cfg is None:
        return Result(SKIP, "not checked: the configuration did not load (see config)")
    try:
        db = target_dbc(target)
    except OmrError:
        return Result(SKIP, "not checked: no DBC (see dbc)")
    link = system.link(target.channel).link if target.socketcan else None
    if link is not None and link.bitrate:
        bitrate, source = link.bitrate, f"{link.name}'s bitrate"
    else:
        bitrate, source = target.cfg.bus.bitrate, "[bus] bitrate"
    rate = target.cfg.controller.rate_hz
    try:
        traffic = motor_traffic(target.cfg, db)
    except OmrError:
        return Result(SKIP, "not checked: the motor link cannot be built (see config)")
    load = bus_load(db, rate, bitrate, traffic)
    text = (f"{load.fraction:.0%} of {bitrate} bit/s ({source}) at {rate:g} Hz, "
            f"{load.frames_per_s:.0f} frames/s with worst-case bit stuffing")
    if target.interface == "virtual" or (link is not None and link.kind == "vcan"):
        return Result(OK, f"{text} (virtual bus: no physical limit)")
    found = bus_load_problems(replace(target.cfg, "bus", bitrate=bitrate), db)
    if not found:
        return Result(OK, text)
    margin = math.floor(max_rate_hz(db, bitrate, BUS_LOAD_WARN_FRACTION, traffic))
    fix = (f"set controller.rate_hz = {margin} in {target.config_name} and bake the tables "
           "again (or raise the bitrate of every node)")
    return Result(FAIL if found[0].severity == ERROR else WARN, f"{text}: {found[0].reason}",
                  fix)


#: Every check, in report order.
CHECKS: tuple[tuple[str, Check], ...] = (
    ("config", check_config_file),
    ("can-link", check_can_link),
    ("bitrate", check_bitrate),
    ("txqueuelen", check_txqueuelen),
    ("restart-ms", check_restart_ms),
    ("bus-state", check_bus_state),
    ("can-socket", check_can_socket),
    ("rt-priority", check_rt_priority),
    ("memlock", check_memlock),
    ("cpu-governor", check_cpu_governor),
    ("cpu-affinity", check_cpu_affinity),
    ("throttling", check_throttling),
    ("dbc", check_dbc),
    ("tables", check_tables),
    ("bus-load", check_bus_load),
)


def run_checks(system: System, target: Target,
               checks: Sequence[tuple[str, Check]] = CHECKS) -> list[CheckResult]:
    """Run ``checks`` in order; each one's result, named."""
    out = []
    for name, check in checks:
        r = check(system, target)
        out.append(CheckResult(name, r.status, r.finding, r.fix))
    return out


def counts(results: Sequence[CheckResult]) -> dict[str, int]:
    """How many results have each status."""
    return {s: sum(1 for r in results if r.status == s) for s in STATUSES}


def any_failed(results: Sequence[CheckResult]) -> bool:
    """Whether a check failed (warnings do not fail the doctor)."""
    return any(r.status == FAIL for r in results)
