"""``omr-fw doctor``: every check against a fake machine (a directory tree, canned ``ip -json``).

Nothing here looks at the real machine: :class:`omr_fw.doctor.System` gets a tmp_path root, a
runner that answers from a table, fake resource limits and a fake CAN socket probe.
"""

from __future__ import annotations

import errno
import json
import math
import resource
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from omr_fw import doctor as d
from omr_fw.commands import doctor as doctor_cmd
from omr_fw.config import Config, load_config, replace
from omr_fw.protocol.busload import max_rate_hz
from omr_fw.protocol.dbc import default_dbc_path, load_dbc

# What iproute2 (6.1, bookworm) prints for an MCP2515 HAT brought up by
# `ip link set can0 up type can bitrate 500000 restart-ms 100` with `txqueuelen 1000`:
# `ip -details -statistics -json link show can0` (keys as in ip/iplink_can.c and ipaddress.c;
# the mcp251x driver reports half the 16 MHz crystal as its clock).
IP_JSON_MCP2515 = """[{"ifindex":3,"ifname":"can0","flags":["NOARP","UP","LOWER_UP","ECHO"],
"mtu":16,"qdisc":"pfifo_fast","operstate":"UP","linkmode":"DEFAULT","group":"default",
"txqlen":1000,"link_type":"can","promiscuity":0,"allmulti":0,"min_mtu":0,"max_mtu":0,
"linkinfo":{"info_kind":"can","info_data":{"state":"ERROR-ACTIVE",
"berr_counter":{"tx":0,"rx":0},"restart_ms":100,"bittiming":{"bitrate":500000,
"sample_point":"0.875","tq":125,"prop_seg":6,"phase_seg1":7,"phase_seg2":2,"sjw":1,"brp":1},
"bittiming_const":{"name":"mcp251x","tseg1":{"min":3,"max":16},"tseg2":{"min":2,"max":8},
"sjw":{"min":1,"max":4},"brp":{"min":1,"max":64},"brp_inc":1},"clock":8000000},
"info_xstats":{"restarts":0,"bus_error":0,"arbitration_lost":0,"error_warning":0,
"error_passive":0,"bus_off":0}},"num_tx_queues":1,"num_rx_queues":1,"gso_max_size":65536,
"gso_max_segs":65535,"tso_max_size":65536,"tso_max_segs":65535,"gro_max_size":65536,
"parentbus":"spi","parentdev":"spi0.0","stats64":{"rx":{"bytes":81920,"packets":10240,
"errors":0,"dropped":0,"over_errors":0,"multicast":0},"tx":{"bytes":40960,"packets":5120,
"errors":0,"dropped":0,"carrier_errors":0,"collisions":0}}}]"""

# The same interface as the kernel leaves it at boot without systemd-networkd: down, never
# configured (no bittiming), txqueuelen 10, state STOPPED.
IP_JSON_MCP2515_FRESH = """[{"ifindex":3,"ifname":"can0","flags":["NOARP","ECHO"],"mtu":16,
"qdisc":"noop","operstate":"DOWN","linkmode":"DEFAULT","group":"default","txqlen":10,
"link_type":"can","promiscuity":0,"allmulti":0,"min_mtu":0,"max_mtu":0,
"linkinfo":{"info_kind":"can","info_data":{"state":"STOPPED","restart_ms":0,
"bittiming_const":{"name":"mcp251x","tseg1":{"min":3,"max":16},"tseg2":{"min":2,"max":8},
"sjw":{"min":1,"max":4},"brp":{"min":1,"max":64},"brp_inc":1},"clock":8000000},
"info_xstats":{"restarts":0,"bus_error":0,"arbitration_lost":0,"error_warning":0,
"error_passive":0,"bus_off":0}},"num_tx_queues":1,"num_rx_queues":1,"parentbus":"spi",
"parentdev":"spi0.0","stats64":{"rx":{"bytes":0,"packets":0,"errors":0,"dropped":0,
"over_errors":0,"multicast":0},"tx":{"bytes":0,"packets":0,"errors":0,"dropped":0,
"carrier_errors":0,"collisions":0}}}]"""

# A virtual CAN interface (`ip link add dev vcan0 type vcan`): no bit timing, no xstats.
IP_JSON_VCAN = """[{"ifindex":5,"ifname":"vcan0","flags":["NOARP","UP","LOWER_UP"],"mtu":72,
"qdisc":"noqueue","operstate":"UNKNOWN","linkmode":"DEFAULT","group":"default","txqlen":0,
"link_type":"can","promiscuity":0,"allmulti":0,"min_mtu":0,"max_mtu":0,
"linkinfo":{"info_kind":"vcan"},"num_tx_queues":1,"num_rx_queues":1,
"stats64":{"rx":{"bytes":0,"packets":0,"errors":0,"dropped":0,"over_errors":0,"multicast":0},
"tx":{"bytes":0,"packets":0,"errors":0,"dropped":0,"carrier_errors":0,"collisions":0}}}]"""

IP_JSON_ETH0 = """[{"ifindex":2,"ifname":"eth0","flags":["BROADCAST","MULTICAST","UP",
"LOWER_UP"],"mtu":1500,"qdisc":"mq","operstate":"UP","txqlen":1000,"link_type":"ether",
"address":"dc:a6:32:00:00:01"}]"""

NOT_FOUND = d.CommandResult(1, "", 'Device "can0" does not exist.\n')
MIB = 2**20


def ip_argv(channel: str = "can0") -> tuple[str, ...]:
    return ("ip", "-details", "-statistics", "-json", "link", "show", channel)


def mcp2515(**info_data: Any) -> str:
    """The healthy MCP2515 JSON with some keys changed (``linkinfo__info_xstats__bus_off=3``)."""
    entry = json.loads(IP_JSON_MCP2515)[0]
    for path, value in info_data.items():
        node = entry
        *parents, leaf = path.split("__")
        for p in parents:
            node = node[p]
        node[leaf] = value
    return json.dumps([entry])


def with_data(**changes: Any) -> str:
    """The healthy JSON with keys of linkinfo.info_data changed."""
    return mcp2515(**{f"linkinfo__info_data__{k}": v for k, v in changes.items()})


class FakeRunner:
    """Answers commands from a table; anything else is "not installed" (127)."""

    def __init__(self, answers: dict[tuple[str, ...], d.CommandResult]) -> None:
        self.answers = answers
        self.calls: list[tuple[str, ...]] = []

    def __call__(self, argv: Any) -> d.CommandResult:
        self.calls.append(tuple(argv))
        return self.answers.get(tuple(argv), d.CommandResult(127, "", "not found"))


class FakeSocket:
    """Records which channel the check binds to; returns a canned error."""

    def __init__(self, error: OSError | None = None) -> None:
        self.error = error
        self.bound: list[str | None] = []

    def __call__(self, channel: str | None) -> OSError | None:
        self.bound.append(channel)
        return self.error


def write(root: Path, path: str, text: str) -> None:
    p = root / path.lstrip("/")
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)


def machine(tmp_path: Path, *, ip: str | d.CommandResult | None = IP_JSON_MCP2515,
            channel: str = "can0", governor: str | None = "performance", n_cpus: int = 4,
            config_txt: str | None = "dtparam=spi=on\n" + d.OVERLAY_LINE + "\n",
            capeff: int = 0, rtprio: tuple[int, int] = (40, 40),
            memlock: tuple[int, int] = (resource.RLIM_INFINITY, resource.RLIM_INFINITY),
            socket_error: OSError | None = None, throttled: str | None = "throttled=0x0\n",
            access: bool = True, extra_net: dict[str, str] | None = None) -> d.System:
    """A fake Raspberry Pi 4; every argument is one thing that can be wrong on a real one."""
    root = tmp_path / "root"
    root.mkdir(exist_ok=True)
    answers: dict[tuple[str, ...], d.CommandResult] = {}
    if isinstance(ip, d.CommandResult):
        answers[ip_argv(channel)] = ip
    elif ip is not None:
        answers[ip_argv(channel)] = d.CommandResult(0, ip, "")
        write(root, f"/sys/class/net/{channel}/type", f"{d.ARPHRD_CAN}\n")
    write(root, "/sys/class/net/eth0/type", "1\n")
    for name, kind in (extra_net or {}).items():
        write(root, f"/sys/class/net/{name}/type", f"{kind}\n")
    if throttled is not None:
        answers[("vcgencmd", "get_throttled")] = d.CommandResult(0, throttled, "")
    if governor is not None:
        for i in range(n_cpus):
            write(root, f"/sys/devices/system/cpu/cpu{i}/cpufreq/scaling_governor", governor)
    write(root, "/sys/devices/system/cpu/online", f"0-{n_cpus - 1}\n")
    write(root, "/proc/self/status", f"Name:\tomr-fw\nCapInh:\t0000000000000000\n"
                                     f"CapEff:\t{capeff:016x}\nCapBnd:\t000001ffffffffff\n")
    if config_txt is not None:
        write(root, "/boot/firmware/config.txt", config_txt)
    limits = {resource.RLIMIT_RTPRIO: rtprio, resource.RLIMIT_MEMLOCK: memlock}
    return d.System(root=root, runner=FakeRunner(answers), getrlimit=limits.__getitem__,
                    can_socket=FakeSocket(socket_error), access=lambda _p: access)


def robot_cfg(**runtime: Any) -> Config:
    cfg = replace(Config(), "bus", interface="socketcan", channel="can0")
    rt = {"realtime_priority": 40, "mlockall": True, **runtime}
    return replace(cfg, "runtime", **rt)


def bake_fake_tables(path: Path, cfg: Config, rate_hz: float | None = None,
                     max_wheel_speed_rad_s: float = 12.5) -> None:
    """A valid tables file for ``cfg`` without the trajectory maths (the header is what counts)."""
    from omr_fw.tables import COLUMNS, Tables, bake_hash, bake_params, write_tables

    header = {"rate_hz": rate_hz or cfg.controller.rate_hz,
              "columns": [{"name": n, "unit": u, "doc": doc} for n, u, doc in COLUMNS],
              "design": bake_params(cfg), "config_hash": bake_hash(cfg),
              "max_wheel_speed_rad_s": max_wheel_speed_rad_s}
    write_tables(path, Tables(header, np.zeros((5, len(COLUMNS)), dtype=np.float32)))


def target(tmp_path: Path, cfg: Config | None = None, *, channel: str = "can0",
           tables: bool = True, **kw: Any) -> d.Target:
    cfg = cfg if cfg is not None else robot_cfg()
    path = tmp_path / "tables.omrt"
    if tables and not path.exists():
        bake_fake_tables(path, cfg)
    kw.setdefault("interface", cfg.bus.interface)
    kw.setdefault("config_path", "/etc/omr-fw/robot.toml")
    return d.Target(channel=channel, cfg=cfg, tables_path=path, **kw)


def results(system: d.System, tgt: d.Target) -> dict[str, d.CheckResult]:
    return {r.name: r for r in d.run_checks(system, tgt)}


# -- the whole report ----------------------------------------------------------------------------

def test_a_healthy_pi_passes_every_check(tmp_path: Path) -> None:
    res = results(machine(tmp_path), target(tmp_path))
    assert [r.name for r in res.values()] == [name for name, _ in d.CHECKS]
    bad = {n: (r.status, r.finding) for n, r in res.items() if r.status != d.OK}
    assert bad == {}
    assert all(r.fix == "" for r in res.values())
    assert not d.any_failed(list(res.values()))


def test_ip_is_asked_once_for_all_link_checks(tmp_path: Path) -> None:
    system = machine(tmp_path)
    d.run_checks(system, target(tmp_path))
    runner = system._runner
    assert isinstance(runner, FakeRunner)
    assert runner.calls.count(ip_argv()) == 1


def test_parse_ip_link_reads_iproute2_json() -> None:
    link = d.parse_ip_link(IP_JSON_MCP2515, "can0")
    assert link.up
    assert link.kind == "can"
    assert link.link_type == "can"
    assert (link.bitrate, link.restart_ms, link.txqlen, link.clock_hz) == (500000, 100, 1000,
                                                                            8000000)
    assert (link.state, link.berr_tx, link.berr_rx, link.bus_off) == ("ERROR-ACTIVE", 0, 0, 0)
    assert link.parent == "spi/spi0.0"
    fresh = d.parse_ip_link(IP_JSON_MCP2515_FRESH, "can0")
    assert not fresh.up
    assert fresh.bitrate is None
    assert fresh.state == "STOPPED"
    with pytest.raises(ValueError, match="no entry for can1"):
        d.parse_ip_link(IP_JSON_MCP2515, "can1")
    with pytest.raises(ValueError, match="Expecting value"):
        d.parse_ip_link("Device not found", "can0")


# -- can-link ------------------------------------------------------------------------------------

def test_missing_interface_without_overlay_says_to_add_it(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=NOT_FOUND, config_txt="dtparam=audio=on\n"
                                                         "#dtoverlay=mcp2515-can0\n")
    res = results(system, target(tmp_path))
    link = res["can-link"]
    assert link.status == d.FAIL
    assert "can0 does not exist" in link.finding
    assert "no MCP2515 overlay" in link.finding
    assert link.fix.startswith(f"echo '{d.OVERLAY_LINE}' | sudo tee -a "
                               "/boot/firmware/config.txt && sudo reboot")
    for name in ("bitrate", "txqueuelen", "restart-ms", "bus-state"):
        assert res[name].status == d.SKIP, name
    assert d.any_failed(list(res.values()))


def test_missing_interface_with_overlay_points_at_the_probe(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=NOT_FOUND)
    r = d.check_can_link(system, target(tmp_path))
    assert r.status == d.FAIL
    assert "did not probe" in r.finding
    assert d.OVERLAY_LINE in r.finding
    assert r.fix == "dmesg | grep -i -e mcp251x -e spi"


def test_missing_interface_off_a_pi_names_the_can_interfaces_there(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=NOT_FOUND, config_txt=None,
                     extra_net={"can1": str(d.ARPHRD_CAN), "wlan0": "1"})
    r = d.check_can_link(system, target(tmp_path))
    assert r.status == d.FAIL
    assert "CAN interfaces here: can1" in r.finding
    assert "not a Raspberry Pi" in r.finding
    assert r.fix.startswith("sudo modprobe vcan && sudo ip link add dev vcan0 type vcan")


def test_missing_vcan_gives_the_vcan_commands(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=d.CommandResult(1, "", 'Device "vcan3" does not exist.\n'),
                     channel="vcan3")
    r = d.check_can_link(system, target(tmp_path, channel="vcan3"))
    assert r.status == d.FAIL
    assert r.fix == ("sudo modprobe vcan && sudo ip link add dev vcan3 type vcan && "
                     "sudo ip link set vcan3 up")


def test_ip_not_installed(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=None)
    r = d.check_can_link(system, target(tmp_path))
    assert (r.status, r.fix) == (d.FAIL, "sudo apt install iproute2")
    assert "not installed" in r.finding


def test_interface_down_gives_the_up_command_and_bitrate_is_still_checked(
        tmp_path: Path) -> None:
    res = results(machine(tmp_path, ip=IP_JSON_MCP2515_FRESH), target(tmp_path))
    assert res["can-link"].status == d.FAIL
    assert res["can-link"].fix == "sudo ip link set can0 up type can bitrate 500000 restart-ms 100"
    assert res["bitrate"].status == d.FAIL
    assert "never configured" in res["bitrate"].finding
    assert res["txqueuelen"].status == d.WARN
    assert res["restart-ms"].status == d.WARN
    assert res["bus-state"].status == d.SKIP


def test_a_non_can_interface_fails(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=IP_JSON_ETH0, channel="eth0")
    r = d.check_can_link(system, target(tmp_path, channel="eth0"))
    assert r.status == d.FAIL
    assert "link type ether" in r.finding


def test_unreadable_ip_output_is_a_failure_not_a_crash(tmp_path: Path) -> None:
    r = d.check_can_link(machine(tmp_path, ip="not json"), target(tmp_path))
    assert r.status == d.FAIL
    assert "cannot read ip's JSON" in r.finding


# -- bitrate, txqueuelen, restart-ms -------------------------------------------------------------

def test_bitrate_other_than_the_config_fails(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=with_data(bittiming={"bitrate": 250000}))
    r = d.check_bitrate(system, target(tmp_path))
    assert r.status == d.FAIL
    assert "runs at 250000 bit/s, [bus] bitrate is 500000" in r.finding
    assert r.fix == ("sudo ip link set can0 down && sudo ip link set can0 type can bitrate "
                     "500000 restart-ms 100 && sudo ip link set can0 up")


def test_bitrate_matching_the_config_is_ok(tmp_path: Path) -> None:
    r = d.check_bitrate(machine(tmp_path), target(tmp_path))
    assert r.status == d.OK
    assert "500000 bit/s" in r.finding
    assert "8 MHz" in r.finding


@pytest.mark.parametrize(("txqlen", "status"), [(10, d.WARN), (999, d.WARN), (1000, d.OK),
                                                 (4096, d.OK)])
def test_txqueuelen(tmp_path: Path, txqlen: int, status: str) -> None:
    r = d.check_txqueuelen(machine(tmp_path, ip=mcp2515(txqlen=txqlen)), target(tmp_path))
    assert r.status == status
    if status == d.WARN:
        assert r.fix == "sudo ip link set can0 txqueuelen 1000"
        assert "ENOBUFS" in r.finding


@pytest.mark.parametrize(("ms", "status"), [(0, d.WARN), (100, d.OK), (1000, d.OK),
                                             (5000, d.WARN)])
def test_restart_ms(tmp_path: Path, ms: int, status: str) -> None:
    r = d.check_restart_ms(machine(tmp_path, ip=with_data(restart_ms=ms)), target(tmp_path))
    assert r.status == status
    if status == d.WARN:
        assert r.fix == ("sudo ip link set can0 down && sudo ip link set can0 type can "
                         "restart-ms 100 && sudo ip link set can0 up")


# -- bus state ------------------------------------------------------------------------------------

def test_bus_off_fails_and_offers_a_manual_restart_without_restart_ms(tmp_path: Path) -> None:
    ip = mcp2515(linkinfo__info_data__state="BUS-OFF", linkinfo__info_data__restart_ms=0,
                 linkinfo__info_data__berr_counter={"tx": 255, "rx": 0},
                 linkinfo__info_xstats__bus_off=1, operstate="DOWN",
                 flags=["NOARP", "UP", "ECHO"])
    r = d.check_bus_state(machine(tmp_path, ip=ip), target(tmp_path))
    assert r.status == d.FAIL
    assert r.finding.startswith("BUS-OFF")
    assert "120 Ω termination" in r.finding
    assert r.fix == "sudo ip link set can0 type can restart"


def test_bus_off_with_restart_ms_says_it_restarts_itself(tmp_path: Path) -> None:
    ip = with_data(state="BUS-OFF")
    r = d.check_bus_state(machine(tmp_path, ip=ip), target(tmp_path))
    assert r.status == d.FAIL
    assert "restarts by itself every 100 ms" in r.fix


def test_error_passive_without_receive_errors_means_nobody_acknowledges(tmp_path: Path) -> None:
    ip = with_data(state="ERROR-PASSIVE", berr_counter={"tx": 128, "rx": 0})
    r = d.check_bus_state(machine(tmp_path, ip=ip), target(tmp_path))
    assert r.status == d.WARN
    assert "nobody acknowledges" in r.finding
    assert "tx 128 rx 0" in r.finding
    assert r.fix == "watch -n 1 ip -details -statistics link show can0"


def test_error_warning_with_receive_errors_points_at_wiring(tmp_path: Path) -> None:
    ip = with_data(state="ERROR-WARNING", berr_counter={"tx": 40, "rx": 100})
    r = d.check_bus_state(machine(tmp_path, ip=ip), target(tmp_path))
    assert r.status == d.WARN
    assert "termination" in r.finding
    assert "acknowledges" not in r.finding


def test_past_bus_off_and_overruns_warn_while_error_active(tmp_path: Path) -> None:
    ip = mcp2515(linkinfo__info_xstats__bus_off=3, linkinfo__info_xstats__restarts=3)
    r = d.check_bus_state(machine(tmp_path, ip=ip), target(tmp_path))
    assert r.status == d.WARN
    assert "3 bus-off events" in r.finding
    ip = mcp2515(stats64__rx__over_errors=17)
    r = d.check_bus_state(machine(tmp_path, ip=ip), target(tmp_path))
    assert r.status == d.WARN
    assert "17 receive overruns" in r.finding


def test_a_virtual_can_interface_has_nothing_to_tune(tmp_path: Path) -> None:
    cfg = replace(robot_cfg(), "bus", channel="vcan0")
    res = results(machine(tmp_path, ip=IP_JSON_VCAN, channel="vcan0"),
                  target(tmp_path, cfg, channel="vcan0"))
    for name in ("can-link", "bitrate", "txqueuelen", "restart-ms", "bus-state", "bus-load"):
        assert res[name].status == d.OK, (name, res[name].finding)
    assert "virtual" in res["bus-load"].finding


# -- opening the bus -----------------------------------------------------------------------------

def test_can_socket_is_bound_to_the_interface_and_needs_no_privilege(tmp_path: Path) -> None:
    system = machine(tmp_path)
    r = d.check_can_socket(system, target(tmp_path))
    assert r.status == d.OK
    assert "no group or CAP_NET_RAW" in r.finding
    assert isinstance(system.can_socket, FakeSocket)
    assert system.can_socket.bound == ["can0"]


def test_can_socket_without_interface_is_only_created(tmp_path: Path) -> None:
    system = machine(tmp_path, ip=NOT_FOUND)
    d.check_can_socket(system, target(tmp_path))
    assert isinstance(system.can_socket, FakeSocket)
    assert system.can_socket.bound == [None]


@pytest.mark.parametrize(("code", "fix"), [
    (errno.EAFNOSUPPORT, "sudo modprobe can && sudo modprobe can_raw"),
    (errno.EPROTONOSUPPORT, "sudo modprobe can_raw"),
    (errno.EPERM, "systemctl show omr-fw -p RestrictAddressFamilies  # must include AF_CAN"),
    (errno.ENODEV, "ip -details link show can0"),
])
def test_can_socket_errors(tmp_path: Path, code: int, fix: str) -> None:
    system = machine(tmp_path, socket_error=OSError(code, "refused"))
    r = d.check_can_socket(system, target(tmp_path))
    assert (r.status, r.fix) == (d.FAIL, fix)


def test_serial_adapter_needs_its_device_and_the_dialout_group(tmp_path: Path) -> None:
    cfg = replace(robot_cfg(), "bus", interface="slcan", channel="/dev/ttyACM0")
    tgt = target(tmp_path, cfg, channel="/dev/ttyACM0")
    r = d.check_can_socket(machine(tmp_path, ip=None), tgt)
    assert r.status == d.FAIL
    assert "does not exist" in r.finding
    write(tmp_path / "root", "/dev/ttyACM0", "")
    r = d.check_can_socket(machine(tmp_path, ip=None, access=False), tgt)
    assert r.status == d.FAIL
    assert r.fix.startswith("sudo usermod -aG dialout $USER")
    assert d.check_can_socket(machine(tmp_path, ip=None), tgt).status == d.OK
    assert d.check_can_link(machine(tmp_path, ip=None), tgt).status == d.SKIP


# -- limits and the CPU --------------------------------------------------------------------------

@pytest.mark.parametrize(("prio", "rtprio", "capeff", "status"), [
    (0, (0, 0), 0, d.OK),
    (40, (0, 0), 0, d.WARN),
    (40, (39, 99), 0, d.WARN),              # the soft limit is what the kernel checks
    (40, (40, 40), 0, d.OK),
    (40, (resource.RLIM_INFINITY, resource.RLIM_INFINITY), 0, d.OK),
    (40, (0, 0), 1 << d.CAP_SYS_NICE, d.OK),
    (60, (99, 99), 0, d.WARN),              # allowed, but above the IRQ threads
])
def test_rt_priority(tmp_path: Path, prio: int, rtprio: tuple[int, int], capeff: int,
                     status: str) -> None:
    system = machine(tmp_path, rtprio=rtprio, capeff=capeff)
    r = d.check_rt_priority(system, target(tmp_path, robot_cfg(realtime_priority=prio)))
    assert r.status == status, r.finding
    if status == d.WARN and prio == 40:
        assert "RLIMIT_RTPRIO is" in r.finding
        assert r.fix.startswith('echo "$USER - rtprio 40" | sudo tee -a '
                                "/etc/security/limits.d/90-omr-fw.conf")
        assert "LimitRTPRIO=40" in r.fix
    if prio == 60:
        assert "IRQ threads" in r.finding
        assert "= 40" in r.fix


@pytest.mark.parametrize(("mlock", "memlock", "capeff", "status"), [
    (False, (8 * MIB, 8 * MIB), 0, d.OK),
    (True, (8 * MIB, 8 * MIB), 0, d.WARN),
    (True, (resource.RLIM_INFINITY, resource.RLIM_INFINITY), 0, d.OK),
    (True, (8 * MIB, 8 * MIB), 1 << d.CAP_IPC_LOCK, d.OK),
])
def test_memlock(tmp_path: Path, mlock: bool, memlock: tuple[int, int], capeff: int,
                 status: str) -> None:
    system = machine(tmp_path, memlock=memlock, capeff=capeff)
    r = d.check_memlock(system, target(tmp_path, robot_cfg(mlockall=mlock)))
    assert r.status == status
    if status == d.WARN:
        assert "8 MiB" in r.finding
        assert "LimitMEMLOCK=infinity" in r.fix


def test_cpu_governor(tmp_path: Path) -> None:
    r = d.check_cpu_governor(machine(tmp_path, governor="ondemand"), target(tmp_path))
    assert r.status == d.WARN
    assert "ondemand on cpu0, cpu1, cpu2, cpu3" in r.finding
    assert r.fix == ("echo performance | sudo tee "
                     "/sys/devices/system/cpu/cpu*/cpufreq/scaling_governor")
    (tmp_path / "perf").mkdir()
    r = d.check_cpu_governor(machine(tmp_path / "perf"), target(tmp_path))
    assert r.status == d.OK
    (tmp_path / "none").mkdir()
    r = d.check_cpu_governor(machine(tmp_path / "none", governor=None), target(tmp_path))
    assert r.status == d.OK
    assert "not scaled" in r.finding


@pytest.mark.parametrize(("cpus", "status"), [((), d.OK), ((3,), d.OK), ((2, 3), d.OK),
                                              ((3, 5), d.WARN)])
def test_cpu_affinity(tmp_path: Path, cpus: tuple[int, ...], status: str) -> None:
    r = d.check_cpu_affinity(machine(tmp_path), target(tmp_path, robot_cfg(cpu_affinity=cpus)))
    assert r.status == status
    if status == d.WARN:
        assert "CPU 5" in r.finding
        assert "0-3" in r.fix


@pytest.mark.parametrize(("out", "status", "text"), [
    ("throttled=0x0\n", d.OK, "no under-voltage"),
    ("throttled=0x50005\n", d.WARN, "now: under-voltage, throttled"),
    ("throttled=0x50000\n", d.WARN, "since boot: under-voltage, throttled"),
    ("throttled=0x80000\n", d.WARN, "cool the CPU"),
])
def test_throttling(tmp_path: Path, out: str, status: str, text: str) -> None:
    r = d.check_throttling(machine(tmp_path, throttled=out), target(tmp_path))
    assert r.status == status
    assert text in r.finding


def test_throttling_is_skipped_off_a_pi_or_without_access(tmp_path: Path) -> None:
    assert d.check_throttling(machine(tmp_path, throttled=None),
                              target(tmp_path)).status == d.SKIP
    system = machine(tmp_path)
    runner = system._runner
    assert isinstance(runner, FakeRunner)
    runner.answers[("vcgencmd", "get_throttled")] = d.CommandResult(
        255, "", "VCHI initialization failed\n")
    r = d.check_throttling(system, target(tmp_path))
    assert r.status == d.SKIP
    assert "VCHI initialization failed" in r.finding


# -- DBC, tables, bus load, config ---------------------------------------------------------------

def test_dbc_of_another_protocol_version_fails(tmp_path: Path) -> None:
    other = tmp_path / "v5.dbc"
    other.write_text(default_dbc_path().read_text().replace('BA_ "OmrDbcVersion" 4;',
                                                            'BA_ "OmrDbcVersion" 5;'))
    r = d.check_dbc(machine(tmp_path), target(tmp_path, dbc_path=str(other)))
    assert r.status == d.FAIL
    assert "OmrDbcVersion 5" in r.finding
    r = d.check_dbc(machine(tmp_path), target(tmp_path))
    assert r.status == d.OK
    assert "OmrDbcVersion 4" in r.finding


def test_missing_tables_say_how_to_bake_and_copy(tmp_path: Path) -> None:
    r = d.check_tables(machine(tmp_path), target(tmp_path, tables=False))
    assert r.status == d.FAIL
    assert "no tables file" in r.finding
    assert r.fix.startswith("omr-fw bake-tables --config /etc/omr-fw/robot.toml -o tables.omrt")
    assert r.fix.endswith(f"scp tables.omrt <robot>: && ssh <robot> sudo install -m 0644 "
                          f"tables.omrt {tmp_path / 'tables.omrt'}")


def test_tables_baked_for_another_rate_or_corrupted_fail(tmp_path: Path) -> None:
    path = tmp_path / "tables.omrt"
    bake_fake_tables(path, robot_cfg(), rate_hz=50.0)
    r = d.check_tables(machine(tmp_path), target(tmp_path))
    assert r.status == d.FAIL
    assert "50 Hz" in r.finding
    assert "100 Hz" in r.finding
    path.write_bytes(b"\x89OMRTBL\n" + b"\0" * 40)
    r = d.check_tables(machine(tmp_path), target(tmp_path))
    assert r.status == d.FAIL
    assert str(path) in r.finding


def test_tables_above_the_wheel_speed_limit_fail(tmp_path: Path) -> None:
    bake_fake_tables(tmp_path / "tables.omrt", robot_cfg(), max_wheel_speed_rad_s=31.0)
    r = d.check_tables(machine(tmp_path), target(tmp_path))
    assert r.status == d.FAIL
    assert "31.00 rad/s" in r.finding


def test_matching_tables_are_ok(tmp_path: Path) -> None:
    r = d.check_tables(machine(tmp_path), target(tmp_path))
    assert r.status == d.OK
    assert "5 rows at 100 Hz" in r.finding


@pytest.mark.parametrize(("bitrate", "status"), [(500000, d.OK), (125000, d.WARN),
                                                  (100000, d.FAIL)])
def test_bus_load_uses_the_interfaces_real_bitrate(tmp_path: Path, bitrate: int,
                                                    status: str) -> None:
    system = machine(tmp_path, ip=with_data(bittiming={"bitrate": bitrate}))
    r = d.check_bus_load(system, target(tmp_path))
    assert r.status == status, r.finding
    assert f"of {bitrate} bit/s (can0's bitrate) at 100 Hz" in r.finding
    db = load_dbc()
    if status == d.FAIL:
        assert f"highest rate that fits is {math.floor(max_rate_hz(db, bitrate))} Hz" \
            in r.finding
    if status != d.OK:
        assert r.fix.startswith(f"set controller.rate_hz = "
                                f"{math.floor(max_rate_hz(db, bitrate, 0.7))} in ")


def test_bus_load_falls_back_to_the_configured_bitrate(tmp_path: Path) -> None:
    r = d.check_bus_load(machine(tmp_path, ip=NOT_FOUND), target(tmp_path))
    assert r.status == d.OK
    assert "([bus] bitrate)" in r.finding


def test_a_config_that_does_not_load_fails_and_skips_what_needs_it(tmp_path: Path) -> None:
    bad = tmp_path / "robot.toml"
    bad.write_text("[controller]\nrate_hz = -5\n")
    tgt = d.make_target(str(bad), [], "can0", str(tmp_path / "tables.omrt"))
    assert tgt.cfg is None
    assert "rate_hz" in tgt.config_error
    res = results(machine(tmp_path), tgt)
    assert res["config"].status == d.FAIL
    assert res["config"].fix == f"omr-fw config check {bad}"
    for name in ("bitrate", "rt-priority", "memlock", "cpu-affinity", "tables", "bus-load"):
        assert res[name].status == d.SKIP, name
    assert res["can-link"].status == d.OK


def test_a_config_with_a_contradiction_fails(tmp_path: Path) -> None:
    cfg = replace(robot_cfg(), "timeouts", pose_timeout_s=0.001)
    r = d.check_config_file(machine(tmp_path), target(tmp_path, cfg))
    assert r.status == d.FAIL
    assert "timeouts.pose_timeout_s" in r.finding


def test_a_config_the_bus_cannot_carry_fails(tmp_path: Path) -> None:
    cfg = replace(robot_cfg(), "limits", wheel_speed_limit_rad_s=90.0)
    r = d.check_config_file(machine(tmp_path), target(tmp_path, cfg))
    assert r.status == d.FAIL
    assert r.finding.startswith("90 rad/s at the wheel (gear ratio 1 of wheels.w1")
    assert "W1_SpeedCmd of MotorCmdA" in r.finding
    assert "limits.wheel_speed_limit_rad_s" in r.finding


def test_make_target_takes_channel_and_interface_from_the_config(tmp_path: Path) -> None:
    f = tmp_path / "robot.toml"
    f.write_text('[bus]\ninterface = "socketcan"\nchannel = "can1"\nbitrate = 250000\n')
    tgt = d.make_target(str(f), [], None, None)
    assert (tgt.channel, tgt.interface, tgt.bitrate) == ("can1", "socketcan", 250000)
    assert tgt.cfg == load_config(f)
    assert d.make_target(str(f), [], "can0", None).channel == "can0"


# -- the runner and the command ------------------------------------------------------------------

def test_run_command_never_raises() -> None:
    assert d.run_command(["omr-fw-no-such-program-xyz"]).returncode == 127
    res = d.run_command([sys.executable, "-c", "import sys; print('hi'); sys.exit(3)"])
    assert (res.returncode, res.stdout) == (3, "hi\n")


def _cli_machine(monkeypatch: pytest.MonkeyPatch, system: d.System) -> None:
    monkeypatch.setattr(doctor_cmd, "make_system", lambda: system)


def _robot_toml(tmp_path: Path, **runtime: Any) -> Path:
    f = tmp_path / "robot.toml"
    lines = ["[bus]", 'interface = "socketcan"', 'channel = "can0"', "[runtime]",
             "realtime_priority = 40", "mlockall = true"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in runtime.items()]
    f.write_text("\n".join(lines) + "\n")
    return f


def test_cli_healthy_machine_exits_0_with_a_table(tmp_path: Path, cli: Any,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    cfg_file = _robot_toml(tmp_path)
    bake_fake_tables(tmp_path / "t.omrt", load_config(cfg_file))
    _cli_machine(monkeypatch, machine(tmp_path))
    res = cli("doctor", "--bus", "can0", "--config", str(cfg_file), "--tables",
              str(tmp_path / "t.omrt"))
    assert res.code == 0, res.out
    lines = res.out.splitlines()
    assert lines[0].startswith("omr-fw doctor: can0 (socketcan)")
    assert lines[-1] == f"0 failed, 0 warnings, {len(d.CHECKS)} ok, 0 skipped"
    assert "fix:" not in res.out


def test_cli_json_is_one_object_on_one_line(tmp_path: Path, cli: Any,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    cfg_file = _robot_toml(tmp_path)
    _cli_machine(monkeypatch, machine(tmp_path, ip=NOT_FOUND, governor="ondemand"))
    res = cli("doctor", "--bus", "can0", "--config", str(cfg_file), "--tables",
              str(tmp_path / "none.omrt"), "--json")
    assert res.code == 1
    assert res.out.count("\n") == 1
    assert res.out.endswith("\n")
    report = json.loads(res.out)
    assert report["ok"] is False
    assert report["channel"] == "can0"
    by_name = {c["name"]: c for c in report["checks"]}
    assert set(by_name) == {name for name, _ in d.CHECKS}
    assert by_name["can-link"]["status"] == "fail"
    assert by_name["can-link"]["fix"]
    assert by_name["cpu-governor"]["status"] == "warn"
    assert by_name["tables"]["status"] == "fail"
    assert report["counts"]["fail"] == 2


def test_cli_warnings_alone_exit_0_and_failures_show_their_fix(
        tmp_path: Path, cli: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg_file = _robot_toml(tmp_path)
    tables = tmp_path / "t.omrt"
    bake_fake_tables(tables, load_config(cfg_file))
    _cli_machine(monkeypatch, machine(tmp_path, ip=mcp2515(txqlen=10)))
    res = cli("doctor", "--bus", "can0", "--config", str(cfg_file), "--tables", str(tables))
    assert res.code == 0
    assert "WARN  txqueuelen" in res.out
    assert "fix: sudo ip link set can0 txqueuelen 1000" in res.out
    assert res.out.splitlines()[-1].startswith("0 failed, 1 warnings")
    # The same machine with can0 at the wrong bitrate: a failure, exit 1.
    ip = json.loads(mcp2515(txqlen=10))
    ip[0]["linkinfo"]["info_data"]["bittiming"]["bitrate"] = 1000000
    _cli_machine(monkeypatch, machine(tmp_path, ip=json.dumps(ip)))
    res = cli("doctor", "--bus", "can0", "--config", str(cfg_file), "--tables", str(tables))
    assert res.code == 1
    assert "FAIL  bitrate" in res.out
