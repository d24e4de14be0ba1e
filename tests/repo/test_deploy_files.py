"""The deployment files agree with the command line, the config and the doctor's thresholds.

The unit's ``Exec*=`` lines that run omr-fw are parsed with the real ``omr-fw`` argument parser,
so a renamed flag or sub-command breaks this test rather than the robot's boot.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from omr_fw import doctor
from omr_fw.cli import build_parser
from omr_fw.config import Config
from tests.support.systemd_ini import parse_ini

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
OMR_FW = "/opt/omr-fw/venv/bin/omr-fw"


def exec_argv(value: str) -> list[str]:
    """An Exec line's argv without systemd's prefixes (- @ : + !)."""
    return shlex.split(value.lstrip("-@:+!"))


@pytest.fixture(scope="module")
def unit() -> dict[str, dict[str, list[str]]]:
    return parse_ini(DEPLOY / "omr-fw.service")


def omr_fw_commands(unit: dict[str, dict[str, list[str]]]) -> dict[str, list[list[str]]]:
    out: dict[str, list[list[str]]] = {}
    for key, values in unit["Service"].items():
        if key.startswith("Exec"):
            for v in values:
                argv = exec_argv(v)
                if argv[0] == OMR_FW:
                    out.setdefault(key, []).append(argv[1:])
    return out


def test_unit_runs_real_sub_commands_with_real_flags(unit: dict[str, dict[str, list[str]]]
                                                      ) -> None:
    parser = build_parser()
    cmds = omr_fw_commands(unit)
    assert [a[0] for a in cmds["ExecStart"]] == ["run"]
    assert [a[0] for a in cmds["ExecStopPost"]] == ["safe-stop"]
    assert [a[0] for a in cmds["ExecStartPre"]] == ["doctor"]
    parsed = {}
    for key, argvs in cmds.items():
        for argv in argvs:
            try:
                args = parser.parse_args(argv)
            except SystemExit:
                pytest.fail(f"{key}={' '.join(argv)}: omr-fw rejects these arguments")
            parsed[key] = args
    run, stop, doc = parsed["ExecStart"], parsed["ExecStopPost"], parsed["ExecStartPre"]
    assert run.channel == stop.channel == doc.channel == "can0"
    assert run.config == stop.config == doc.config == "/etc/omr-fw/robot.toml"
    assert run.tables == doc.tables == "/var/lib/omr-fw/tables.omrt"
    assert not run.autostart  # a restart after a crash must come up Idle


def test_unit_settings(unit: dict[str, dict[str, list[str]]]) -> None:
    svc = unit["Service"]
    assert svc["Type"] == ["simple"]
    assert svc["User"] == ["omr-fw"]
    assert svc["WorkingDirectory"] == ["/var/lib/omr-fw"]
    assert svc["KillSignal"] == ["SIGTERM"]
    assert svc["Restart"] == ["on-failure"]
    assert int(svc["TimeoutStopSec"][0]) > 0
    assert int(svc["RestartSec"][0]) > 0
    assert svc["LimitMEMLOCK"] == ["infinity"]
    assert int(svc["LimitRTPRIO"][0]) < doctor.IRQ_THREAD_PRIORITY
    assert "CPUSchedulingPolicy" not in svc  # the firmware sets SCHED_FIFO from its config
    assert "AF_CAN" in svc["RestrictAddressFamilies"][0].split()
    assert "StartLimitBurst" in unit["Unit"]
    assert "StartLimitIntervalSec" in unit["Unit"]
    # ExecStopPost must not mark a clean stop as failed; the doctor only warns.
    assert all(v.startswith("-") for v in svc["ExecStopPost"])
    pre = [v for v in svc["ExecStartPre"] if OMR_FW in v]
    assert pre
    assert all(v.startswith("-") for v in pre)
    # systemd expands $VAR in Exec lines: a shell variable must be written $$VAR.
    for key, values in svc.items():
        if key.startswith("Exec"):
            for v in values:
                assert not re.search(r"(?<!\$)\$(?!\$)[A-Za-z_{]", v), f"{key}: unescaped $"


def test_install_writes_a_priority_the_unit_allows(unit: dict[str, dict[str, list[str]]]
                                                    ) -> None:
    text = (DEPLOY / "install.sh").read_text()
    prio = int(re.search(r"^RT_PRIORITY=(\d+)$", text, re.MULTILINE).group(1))  # type: ignore[union-attr]
    assert prio == doctor.RECOMMENDED_PRIORITY
    assert prio <= int(unit["Service"]["LimitRTPRIO"][0])
    assert re.search(r"^VENV=\$PREFIX/venv$", text, re.MULTILINE)
    assert re.search(r"^PREFIX=/opt/omr-fw$", text, re.MULTILINE)
    assert "--system-site-packages" in text


def test_network_files_match_the_config_and_the_doctor() -> None:
    net = parse_ini(DEPLOY / "80-can0.network")
    assert net["Match"]["Name"] == ["can0"]
    assert int(net["CAN"]["BitRate"][0]) == Config().bus.bitrate
    assert net["CAN"]["RestartSec"] == [f"{doctor.WANT_RESTART_MS}ms"]
    assert net["Link"]["RequiredForOnline"] == ["no"]
    link = parse_ini(DEPLOY / "80-can0.link")
    assert link["Match"]["OriginalName"] == ["can0"]
    assert int(link["Link"]["TransmitQueueLength"][0]) >= doctor.WANT_TXQUEUELEN


def test_config_txt_snippet_has_the_overlay_the_doctor_suggests() -> None:
    lines = [ln for ln in (DEPLOY / "config.txt.snippet").read_text().splitlines()
             if ln and not ln.startswith("#")]
    assert doctor.OVERLAY_LINE in lines
    assert re.fullmatch(r"dtoverlay=mcp2515-can0,oscillator=(8|12|16)000000,interrupt=\d+",
                        doctor.OVERLAY_LINE)


def test_install_sh_is_valid_bash() -> None:
    proc = subprocess.run(["bash", "-n", str(DEPLOY / "install.sh")], capture_output=True,
                          text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    text = (DEPLOY / "install.sh").read_text()
    assert "set -euo pipefail" in text


def test_install_sh_refuses_to_run_without_root(tmp_path: Path) -> None:
    # A PATH holding only a fake `id` that says uid 1000: were the check ever bypassed, the
    # next command would not be found and the script would stop there, touching nothing.
    fake_id = tmp_path / "id"
    fake_id.write_text("#!/bin/sh\necho 1000\n")
    fake_id.chmod(0o755)
    bash = shutil.which("bash")
    assert bash is not None
    proc = subprocess.run([bash, str(DEPLOY / "install.sh")], capture_output=True, text=True,
                          check=False, env={"PATH": str(tmp_path), "HOME": str(tmp_path)},
                          cwd=tmp_path, timeout=10)
    assert proc.returncode == 1
    assert "must run as root" in proc.stderr
    assert proc.stdout == ""
    assert [p.name for p in tmp_path.iterdir()] == ["id"]
