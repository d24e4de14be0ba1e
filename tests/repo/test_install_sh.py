"""``deploy/install.sh`` run for real against a scratch root (``OMR_ROOT``), twice.

The system commands (apt-get, systemctl, useradd, id, install, python3) are recording fakes put
first on PATH: no package is installed, no user is created and no service is touched, and the
owners the script asks for are read from the fake ``install``'s record (a test need not be root
and no ``omr-fw`` user need exist). The fake venv's ``omr-fw`` is this checkout's, so the
configuration the script writes is the one the real command line renders.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from omr_fw.cli import build_parser
from omr_fw.config import load_config
from tests.support.systemd_ini import parse_ini

REPO = Path(__file__).resolve().parents[2]
INSTALL_SH = REPO / "deploy" / "install.sh"
OMR_FW = Path(sys.executable).with_name("omr-fw")
REAL_INSTALL = shutil.which("install")

RECORDER = f"""#!{sys.executable}
import json, os, sys
with open(os.environ["FAKE_LOG"], "a") as f:
    f.write(json.dumps([os.path.basename(sys.argv[0]), *sys.argv[1:]]) + "\\n")
"""

FAKES: dict[str, str] = {
    "apt-get": RECORDER,
    "systemctl": RECORDER,
    "useradd": RECORDER + """marker = os.path.join(os.environ["FAKE_STATE"], "user-" + sys.argv[-1])
open(marker, "w").close()
""",
    "id": f"""#!{sys.executable}
import os, sys
args = sys.argv[1:]
if args == ["-u"]:
    print(0)
    sys.exit(0)
user = args[-1]
sys.exit(0 if os.path.exists(os.path.join(os.environ["FAKE_STATE"], "user-" + user)) else 1)
""",
    # Records -o/-g/-m per target and runs the real install without -o/-g.
    "install": RECORDER + f"""import subprocess
args, keep, owner, group, mode, directory = sys.argv[1:], [], None, None, None, False
it = iter(args)
for a in it:
    if a == "-o":
        owner = next(it)
    elif a == "-g":
        group = next(it)
    elif a == "-m":
        mode = next(it)
        keep += ["-m", mode]
    else:
        directory |= a == "-d"
        keep.append(a)
paths = [a for a in keep if not a.startswith("-") and a != mode]
targets = paths if directory else paths[-1:]
with open(os.environ["FAKE_OWNERS"], "a") as f:
    for t in targets:
        f.write(json.dumps([os.path.abspath(t), owner, group, mode]) + "\\n")
sys.exit(subprocess.call([{REAL_INSTALL!r}, *keep]))
""",
    # `python3 -m venv --system-site-packages DIR`: a venv whose python records pip and whose
    # omr-fw is this checkout's.
    "python3": RECORDER + """assert sys.argv[1:3] == ["-m", "venv"], sys.argv
venv = sys.argv[-1]
os.makedirs(os.path.join(venv, "bin"), exist_ok=True)
py = os.path.join(venv, "bin", "python")
with open(py, "w") as f:
    f.write(os.environ["FAKE_VENV_PYTHON"])
os.chmod(py, 0o755)
""",
}


#: The venv's ``python``: records ``-m pip install``, and "installs" omr-fw as this checkout's.
VENV_PYTHON = RECORDER + f"""omr = os.path.join(os.path.dirname(sys.argv[0]), "omr-fw")
with open(omr, "w") as g:
    g.write('#!/bin/sh\\nexec {OMR_FW} "$@"\\n')
os.chmod(omr, 0o755)
"""


class Installed:
    """One scratch root and the record of what install.sh asked of the system."""

    def __init__(self, tmp: Path) -> None:
        self.root = tmp / "root"
        self.root.mkdir()
        self.fakes = tmp / "fakes"
        self.fakes.mkdir()
        self.state = tmp / "state"
        self.state.mkdir()
        self.log = tmp / "calls.jsonl"
        self.owners_log = tmp / "owners.jsonl"
        for name, text in FAKES.items():
            path = self.fakes / name
            path.write_text(text)
            path.chmod(0o755)

    def run(self) -> subprocess.CompletedProcess[str]:
        env = {k: v for k, v in os.environ.items() if k != "OMR_FW_CONFIG"}
        env.update(PATH=f"{self.fakes}:{env.get('PATH', '/usr/bin:/bin')}",
                   OMR_ROOT=str(self.root), FAKE_LOG=str(self.log),
                   FAKE_STATE=str(self.state), FAKE_OWNERS=str(self.owners_log),
                   FAKE_VENV_PYTHON=VENV_PYTHON)
        proc = subprocess.run(["bash", str(INSTALL_SH)], capture_output=True, text=True,
                              env=env, check=False, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc

    def calls(self, name: str) -> list[list[str]]:
        rows = [json.loads(ln) for ln in self.log.read_text().splitlines()]
        return [r[1:] for r in rows if r[0] == name]

    def owners(self) -> dict[str, tuple[str | None, str | None]]:
        """Target path in the root -> (owner, group) as last asked by install -o/-g."""
        out: dict[str, tuple[str | None, str | None]] = {}
        for line in self.owners_log.read_text().splitlines():
            path, owner, group, _ = json.loads(line)
            out["/" + str(Path(path).relative_to(self.root))] = (owner, group)
        return out

    def path(self, target: str) -> Path:
        return self.root / target.lstrip("/")

    def mode(self, target: str) -> int:
        return stat.S_IMODE(self.path(target).lstat().st_mode)

    def tree(self) -> dict[str, Any]:
        """Every entry under the root: mode, and the link target or the file's bytes."""
        out: dict[str, Any] = {}
        for p in sorted(self.root.rglob("*")):
            st = p.lstat()
            key = "/" + str(p.relative_to(self.root))
            if stat.S_ISLNK(st.st_mode):
                out[key] = ("link", str(p.readlink()))
            elif p.is_dir():
                out[key] = ("dir", stat.S_IMODE(st.st_mode))
            else:
                out[key] = ("file", stat.S_IMODE(st.st_mode), p.read_bytes())
        return out


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Installed, str]:
    inst = Installed(tmp_path_factory.mktemp("install"))
    return inst, inst.run().stdout


def test_omr_fw_is_on_the_path(installed: tuple[Installed, str]) -> None:
    inst, _ = installed
    link = inst.path("/usr/local/bin/omr-fw")
    assert link.is_symlink()
    assert str(link.readlink()) == "/opt/omr-fw/venv/bin/omr-fw"  # the target's path, not R's
    # The link's target exists only in the scratch root; its counterpart there runs.
    run = subprocess.run([str(inst.path("/opt/omr-fw/venv/bin/omr-fw")), "--version"],
                         capture_output=True, text=True, check=True)
    assert run.stdout.strip()


def test_directories_modes_and_owners(installed: tuple[Installed, str]) -> None:
    inst, _ = installed
    owners = inst.owners()
    assert inst.mode("/var/lib/omr-fw") == 0o755
    assert owners["/var/lib/omr-fw"] == ("omr-fw", "omr-fw")
    assert inst.mode("/var/lib/omr-fw/blackbox") == 0o750
    assert owners["/var/lib/omr-fw/blackbox"] == ("omr-fw", "omr-fw")
    assert inst.mode("/etc/omr-fw") == 0o755
    assert inst.mode("/etc/omr-fw/robot.toml") == 0o644
    assert inst.mode("/etc/systemd/system/omr-fw.service") == 0o644
    assert inst.calls("useradd") == [["--system", "--user-group", "--home-dir", "/var/lib/omr-fw",
                                      "--no-create-home", "--shell", "/usr/sbin/nologin",
                                      "omr-fw"]]
    apt = inst.calls("apt-get")
    assert apt[0] == ["update"]
    assert {"python3-can", "python3-numpy", "python3-venv", "can-utils"} <= set(apt[1])
    assert inst.calls("python3") == [["-m", "venv", "--system-site-packages",
                                      str(inst.path("/opt/omr-fw/venv"))]]


def test_unit_and_network_files_installed_and_enabled(installed: tuple[Installed, str]) -> None:
    inst, _ = installed
    deploy = REPO / "deploy"
    for src, dst in (("omr-fw.service", "/etc/systemd/system/omr-fw.service"),
                     ("80-can0.network", "/etc/systemd/network/80-can0.network"),
                     ("80-can0.link", "/etc/systemd/network/80-can0.link")):
        assert inst.path(dst).read_bytes() == (deploy / src).read_bytes(), dst
    unit = parse_ini(inst.path("/etc/systemd/system/omr-fw.service"))
    # systemd applies StateDirectoryMode= at every start: it must keep what install.sh made.
    assert int(unit["Service"]["StateDirectoryMode"][0], 8) == inst.mode("/var/lib/omr-fw")
    calls = inst.calls("systemctl")
    assert ["daemon-reload"] in calls
    assert ["enable", "omr-fw.service"] in calls
    assert ["enable", "systemd-networkd.service"] in calls
    assert not any(c[:1] == ["start"] and "omr-fw" in c[-1] for c in calls)


def test_written_config_is_for_can0_with_a_host_deadman(installed: tuple[Installed, str]
                                                        ) -> None:
    inst, _ = installed
    cfg = load_config(inst.path("/etc/omr-fw/robot.toml"))
    assert cfg.bus.channel == "can0"
    assert cfg.bus.interface == "socketcan"
    assert cfg.runtime.realtime_priority == 40
    assert cfg.runtime.blackbox_dir == "/var/lib/omr-fw/blackbox"
    assert 0.0 < cfg.monitor.host_heartbeat_timeout_s <= 1.0


def _next_step(stdout: str, number: int) -> list[str]:
    m = re.search(rf"^\s+{number}\. (.*(?:\n\s{{5,}}\S.*)*)", stdout, re.MULTILINE)
    assert m, stdout
    lines = [ln.strip() for ln in m.group(1).splitlines()]
    return [ln for ln in lines if ln.startswith(("sudo ", "omr-fw "))]


def test_printed_steps_run_as_written_for_a_login_user(installed: tuple[Installed, str],
                                                       tmp_path: Path) -> None:
    """Step 2 puts the tables where step 3's command, run without sudo, can read them."""
    inst, out = installed
    copy = shlex.split(_next_step(out, 2)[0])
    assert copy[:2] == ["sudo", "install"]
    mode = int(copy[copy.index("-m") + 1], 8)
    dest = copy[-1]
    doctor = shlex.split(_next_step(out, 3)[0])
    assert doctor[0] == "omr-fw"  # on PATH through /usr/local/bin
    args = build_parser().parse_args(doctor[1:])
    assert args.tables == dest
    assert args.config == "/etc/omr-fw/robot.toml"
    # Put a file there as step 2 does, then check "other" can reach and read it.
    src = tmp_path / "tables.omrt"
    src.write_bytes(b"x")
    target = inst.path(dest)
    subprocess.run([str(REAL_INSTALL), "-m", f"{mode:o}", str(src), str(target)], check=True)
    assert stat.S_IMODE(target.stat().st_mode) & stat.S_IROTH
    parent = Path(dest).parent
    while str(parent) != "/":
        assert inst.mode(str(parent)) & stat.S_IXOTH, parent
        parent = parent.parent
    target.unlink()
    hold = _next_step(out, 5)
    assert hold
    hold_argv = shlex.split(hold[0].split("(")[0])
    assert hold_argv[:3] == ["omr-fw", "host", "hold"]
    assert build_parser().parse_args(hold_argv[1:]).channel == "can0"


def test_running_it_twice_changes_nothing(installed: tuple[Installed, str]) -> None:
    inst, _ = installed
    (inst.path("/etc/omr-fw/robot.toml")).write_text(
        inst.path("/etc/omr-fw/robot.toml").read_text() + "# edited for this robot\n")
    before = inst.tree()
    n_useradd, n_pip = len(inst.calls("useradd")), len(inst.calls("python"))
    out = inst.run().stdout
    assert inst.tree() == before  # the edited config is left alone, nothing else moves
    assert "robot.toml exists, left alone" in out
    assert len(inst.calls("useradd")) == n_useradd  # the user exists now
    assert len(inst.calls("python3")) == 1  # the venv exists
    pips = inst.calls("python")
    assert len(pips) == n_pip + 1  # omr-fw itself is upgraded
    assert pips[-1][:4] == ["-m", "pip", "install", "--upgrade"]
