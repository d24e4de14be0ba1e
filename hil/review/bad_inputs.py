"""Bad inputs: every way a flag or a file can be wrong, each under the commands that read it.

The list is generated, not hand-picked: every key of every configuration section gets the
values no key may take (NaN, infinities, an integer of 10^400, a string, an array, a table;
timeouts, counts and monitor times also 10^300 and 2^62), as a file and as ``--set``; the
tables file, the DBC, the plant file and the ``--inject`` strings get their corruptions;
the special files (``/dev/zero``, ``/dev/urandom``, a FIFO, a directory, a missing path) go
wherever a file is read; and the flags get out-of-range values. Each case is one input; its
runs are the commands it goes to. Every run must end as :func:`hil.review.child.judge_error_run`
says: one ``error:`` line, a positive exit status, no traceback, in bounded time and memory.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import struct
import tempfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from hil.review.child import judge_error_run, run_child, shell_line
from hil.review.core import Case, Verdict
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.protocol.dbc import default_dbc_path
from omr_fw.tables import tables_to_bytes

KLASS = "bad-inputs"
#: A file's content: bytes, or a function of the workspace that writes it at the given path.
Maker = Callable[["Workspace", Path], None]


class Workspace:
    """A scratch directory with the valid files the corruptions start from (made on demand)."""

    def __init__(self) -> None:
        """Create the directory (removed by :meth:`cleanup`)."""
        self.root = Path(tempfile.mkdtemp(prefix="omr-review-"))

    def cleanup(self) -> None:
        """Remove everything the cases left."""
        shutil.rmtree(self.root, ignore_errors=True)

    def case_dir(self, name: str) -> Path:
        """An empty directory for one case (its cwd: black boxes and logs land there)."""
        path = self.root / name.replace("/", "_")
        shutil.rmtree(path, ignore_errors=True)
        path.mkdir(parents=True)
        return path

    @cached_property
    def tables_bytes(self) -> bytes:
        """A valid tables file at the defaults (baked in this process)."""
        return tables_to_bytes(bake(load_config(None, [])))

    @cached_property
    def dbc_text(self) -> str:
        """The shipped DBC."""
        return default_dbc_path().read_text(encoding="utf-8")


# --------------------------------------------------------------------------- special files


def _fifo(_ws: Workspace, path: Path) -> None:
    os.mkfifo(path)


def _directory(_ws: Workspace, path: Path) -> None:
    path.mkdir()


def _symlink_to(target: str) -> Maker:
    def make(_ws: Workspace, path: Path) -> None:
        path.symlink_to(target)
    return make


def _missing(_ws: Workspace, _path: Path) -> None:
    return None


SPECIAL: dict[str, Maker] = {
    "dev-zero": _symlink_to("/dev/zero"),
    "dev-urandom": _symlink_to("/dev/urandom"),
    "fifo": _fifo,
    "directory": _directory,
    "missing": _missing,
}


def _bytes(content: bytes) -> Maker:
    def make(_ws: Workspace, path: Path) -> None:
        path.write_bytes(content)
    return make


def _text(content: str) -> Maker:
    return _bytes(content.encode("utf-8"))


# --------------------------------------------------------------------------- configuration

#: Values no configuration key may take (TOML right-hand sides).
ANY_KEY_BAD = {"nan": "nan", "inf": "inf", "-inf": "-inf", "big-int": "1" + "0" * 400,
               "string": '"x"', "array": "[1, 2]", "table": "{ a = 1 }"}
#: Values a timeout, a count or a monitor time may not take: beyond any safe bound.
HUGE_BAD = {"1e300": "1e300", "2-62": str(2 ** 62)}
#: Sections whose every key is a time, a count or a tolerance of a monitor.
BOUNDED_SECTIONS = ("timeouts", "monitor")
BOUNDED_KEYS = ("pose.max_age_s", "runtime.blackbox_s", "runtime.arming_timeout_s",
                "runtime.max_frames_per_tick", "runtime.max_backlog_s")
#: Free-form strings: any text is a name there (an interface, a channel, a directory).
FREE_TEXT = ("bus.interface", "bus.channel", "runtime.blackbox_dir", "bus.dbc_sha256")
#: Keys an array of small integers is a valid value of (CPUs 1 and 2).
ARRAY_VALID = ("runtime.cpu_affinity",)


def config_keys() -> list[tuple[str, str]]:
    """Every (section.key, annotation) of the configuration, wheels as ``wheels.w1``."""
    out: list[tuple[str, str]] = []
    for sec in dataclasses.fields(Config):
        section = getattr(Config(), sec.name)
        if sec.name == "wheels":
            for wheel in dataclasses.fields(section):
                wcfg = getattr(section, wheel.name)
                out += [(f"wheels.{wheel.name}.{f.name}", str(f.type))
                        for f in dataclasses.fields(wcfg)]
            continue
        out += [(f"{sec.name}.{f.name}", str(f.type)) for f in dataclasses.fields(section)]
    return out


def _toml(key: str, value: str) -> str:
    *sections, name = key.split(".")
    return f"[{'.'.join(sections)}]\n{name} = {value}\n"


def config_inputs() -> list[tuple[str, str, str]]:
    """(case slug, key, TOML value) for every key and every value it must refuse."""
    out: list[tuple[str, str, str]] = []
    rotating = ("string", "array", "table", "inf", "-inf")
    for i, (key, _annotation) in enumerate(config_keys()):
        if key in FREE_TEXT:
            continue
        # Every key: NaN or 10^400, and one of the other kinds, in turn.
        kinds = ["nan" if i % 2 else "big-int", rotating[i % len(rotating)]]
        if key.startswith(("bus.dbc", "runtime.blackbox_dir")) and "string" in kinds:
            kinds.remove("string")
        if key in ARRAY_VALID and "array" in kinds:
            kinds.remove("array")
        values = {kind: ANY_KEY_BAD[kind] for kind in kinds}
        if key.split(".")[0] in BOUNDED_SECTIONS or key in BOUNDED_KEYS:
            values.update(HUGE_BAD)
        out += [(f"{key}={slug}", key, value) for slug, value in values.items()]
    out += [
        ("runtime.realtime_priority=99", "runtime.realtime_priority", "99"),
        ("runtime.blackbox_s=1e5", "runtime.blackbox_s", "1e5"),
        ("trajectory.control_points_m=[]", "trajectory.control_points_m", "[]"),
        ("trajectory.control_points_m=one", "trajectory.control_points_m", "[[0.0, 0.0]]"),
        ("trajectory.control_points_m=2000",
         "trajectory.control_points_m",
         "[" + ", ".join(f"[{i * 0.01:.2f}, {(i % 7) * 0.01:.2f}]" for i in range(2000)) + "]"),
        ("trajectory.control_points_m=deep", "trajectory.control_points_m",
         "[" * 5000 + "]" * 5000),
        ("trajectory.heading_schedule=beyond", "trajectory.heading_schedule", "[[2.0, 0.0]]"),
        ("controller.rate_hz=20000", "controller.rate_hz", "20000"),
        ("controller.rate_hz=1e-9", "controller.rate_hz", "1e-9"),
        ("controller.design=bogus", "controller.design", '"bogus"'),
        ("plant.integration_step_s=1e-12", "plant.integration_step_s", "1e-12"),
    ]
    return out


def _config_file_cases(ws: Workspace) -> list[Case]:
    cases: list[Case] = []
    inputs = config_inputs()
    for i, (slug, key, value) in enumerate(inputs):
        if key.startswith("plant."):
            continue
        commands: list[tuple[str, list[str]]] = [("omr-fw", ["config", "check", "{F}"])]
        # A second reader of the monitors' bounds: the firmware's run (refused before any bus).
        if key.split(".")[0] in BOUNDED_SECTIONS or key in BOUNDED_KEYS:
            commands.append(("omr-fw", ["run", "-i", "virtual", "--config", "{F}"]))
        cases.append(_file_case(ws, f"config/{slug}", "robot.toml", _text(_toml(key, value)),
                                commands))
        # The same value as --set, for every seventh (the command line's parser).
        if i % 7 == 0 and "\n" not in value and len(value) < 200:
            cases.append(_flags_case(ws, f"set/{slug}", [
                ("omr-fw", ["config", "check", "{F}", "--set", f"{key}={value}"])],
                files={"F": _text("")}))
    garbage = {
        "not-toml": _text("[timeouts\npose_timeout_s = \n"),
        "duplicate-key": _text("[pose]\nsource = 'odometry'\nsource = 'both'\n"),
        "unknown-section": _text("[nonsense]\nx = 1\n"),
        "unknown-key": _text("[pose]\nsourse = 'odometry'\n"),
        "binary": _bytes(bytes(range(256)) * 4),
        "utf16": _bytes("[pose]\nsource = 'both'\n".encode("utf-16")),
        "deep-table": _text("a = " + "{ b = " * 3000 + "1" + " }" * 3000 + "\n"),
        "huge-line": _text("x = '" + "a" * 5_000_000 + "'\n"),
        **SPECIAL,
    }
    for slug, maker in garbage.items():
        cases.append(_file_case(ws, f"config/{slug}", "robot.toml", maker, [
            ("omr-fw", ["config", "check", "{F}"]),
            ("omr-fw", ["sim", "--config", "{F}"]),
            ("omr-fw", ["bake-tables", "--config", "{F}", "-o", "t.omrt"]),
            ("omr-fw", ["run", "-i", "virtual", "--config", "{F}"]),
            ("omr-hil", ["plant", "--config", "{F}"])]))
    return cases


# --------------------------------------------------------------------------- tables


def _preamble_file(header: bytes, body: bytes = b"") -> bytes:
    pad = -(16 + len(header)) % 16
    head = header + b" " * pad
    image = struct.pack("<8sII", b"\x89OMRTBL\n", 1, len(head)) + head + body
    return image + struct.pack("<I", zlib.crc32(image))


def _split(image: bytes) -> tuple[dict[str, Any], np.ndarray[Any, Any]]:
    magic, _version, hlen = struct.unpack_from("<8sII", image)
    assert magic == b"\x89OMRTBL\n"
    header = json.loads(image[16:16 + hlen].decode("utf-8"))
    data = np.frombuffer(image[16 + hlen:-4], dtype="<f4").reshape(
        header["n_rows"], header["n_cols"]).copy()
    return header, data


def _resealed(change: Callable[[dict[str, Any], np.ndarray[Any, Any]], None]) -> Maker:
    """A tables file changed and sealed again with a valid CRC (intact, wrong inside)."""
    def make(ws: Workspace, path: Path) -> None:
        header, data = _split(ws.tables_bytes)
        change(header, data)
        text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode("utf-8")
        path.write_bytes(_preamble_file(text, data.astype("<f4").tobytes()))
    return make


def _raw(change: Callable[[bytes], bytes]) -> Maker:
    def make(ws: Workspace, path: Path) -> None:
        path.write_bytes(change(ws.tables_bytes))
    return make


def _col(header: dict[str, Any], name: str) -> int:
    return [c["name"] if isinstance(c, dict) else c for c in header["columns"]].index(name)


def _set_header(key: str, value: Any) -> Callable[[dict[str, Any], Any], None]:
    def change(header: dict[str, Any], _data: Any) -> None:
        header[key] = value
    return change


def _rows(fn: Callable[[dict[str, Any], np.ndarray[Any, Any]], None]
          ) -> Callable[[dict[str, Any], np.ndarray[Any, Any]], None]:
    return fn


def _negative_k3(h: dict[str, Any], d: np.ndarray[Any, Any]) -> None:
    d[:, _col(h, "k3_1_s")] *= -1.0


def _jump(h: dict[str, Any], d: np.ndarray[Any, Any]) -> None:
    d[d.shape[0] // 2:, _col(h, "x_m")] += 5.0


def _fast(h: dict[str, Any], d: np.ndarray[Any, Any]) -> None:
    d[:, _col(h, "vx_m_s")] *= 1e6


def _nan_row(h: dict[str, Any], d: np.ndarray[Any, Any]) -> None:
    d[100, _col(h, "x_m")] = np.nan


def _tables_cases(ws: Workspace) -> list[Case]:
    deep = b'{"a":' * 100_000 + b"1" + b"}" * 100_000
    makers: dict[str, Maker] = {
        "empty": _bytes(b""),
        "magic-only": _bytes(b"\x89OMRTBL\n"),
        "truncated": _raw(lambda b: b[: len(b) // 2]),
        "crc-flipped": _raw(lambda b: b[:-1] + bytes([b[-1] ^ 1])),
        "body-bit": _raw(lambda b: b[:200] + bytes([b[200] ^ 0x10]) + b[201:]),
        "header-len-huge": _raw(lambda b: b[:12] + struct.pack("<I", 0xFFFFFFF0) + b[16:]),
        "header-deep-json": _bytes(_preamble_file(deep)),
        "header-not-object": _bytes(_preamble_file(b"[1, 2, 3]")),
        "header-big-int": _bytes(_preamble_file(b'{"n_rows": 1' + b"0" * 400 + b', "n_cols": 1}')),
        "n_rows-text": _resealed(_set_header("n_rows", "many")),
        "rate_hz-text": _resealed(_set_header("rate_hz", "fast")),
        "rate_hz-nan": _resealed(_set_header("rate_hz", 0.0)),
        "columns-text": _resealed(_set_header("columns", "x_m")),
        "config_hash-other": _resealed(_set_header("config_hash", "0" * 64)),
        "dbc-other": _resealed(_set_header("dbc_sha256", "f" * 64)),
        "max_wheel_speed-text": _resealed(_set_header("max_wheel_speed_rad_s", "fast")),
        "rows-negative-k3": _resealed(_rows(_negative_k3)),
        "rows-5m-jump": _resealed(_rows(_jump)),
        "rows-speed-1e6": _resealed(_rows(_fast)),
        "rows-nan": _resealed(_rows(_nan_row)),
        "random-bytes": _bytes(np.random.default_rng(1).bytes(4096)),
        **SPECIAL,
    }
    cases = []
    for slug, maker in makers.items():
        # An intact file whose contents do not fit (rows, hashes) may still be inspected:
        # only the commands that would fly it must refuse it.
        readers: list[tuple[str, list[str]]] = [] if slug.startswith(
            ("rows-", "config_hash-", "dbc-")) else [("omr-fw", ["tables", "info", "{F}"])]
        cases.append(_file_case(ws, f"tables/{slug}", "t.omrt", maker, [
            *readers, ("omr-fw", ["sim", "--tables", "{F}"]),
            ("omr-fw", ["run", "-i", "virtual", "--tables", "{F}"])]))
    return cases


# --------------------------------------------------------------------------- DBC


def _dbc_edit(edit: Callable[[str], str]) -> Maker:
    def make(ws: Workspace, path: Path) -> None:
        path.write_text(edit(ws.dbc_text), encoding="utf-8")
    return make


def _swap_w1_w2(text: str) -> str:
    return text.replace("W1_SpeedCmd : 16|24", "W1_SpeedCmd : 40|24", 1).replace(
        "W2_SpeedCmd : 40|24", "W2_SpeedCmd : 16|24", 1)


def _without_message(name: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        out, skip = [], False
        for line in text.splitlines():
            if line.startswith("BO_ ") and f" {name}:" in line:
                skip = True
                continue
            if skip and line.startswith(" SG_"):
                continue
            skip = False
            out.append(line)
        return "\n".join(out) + "\n"
    return edit


def _dbc_cases(ws: Workspace) -> list[Case]:
    edits: dict[str, Maker] = {
        "w1-w2-swapped": _dbc_edit(_swap_w1_w2),
        "duplicate-frame-id": _dbc_edit(lambda t: t.replace("BO_ 258 MotorCmdB",
                                                            "BO_ 257 MotorCmdB", 1)),
        "cycle-65535": _dbc_edit(lambda t: t.replace('"GenMsgCycleTime" BO_ 385 10;',
                                                     '"GenMsgCycleTime" BO_ 385 65535;', 1)),
        "no-MotorCmdB": _dbc_edit(_without_message("MotorCmdB")),
        "no-PoseA": _dbc_edit(_without_message("PoseA")),
        "truncated": _dbc_edit(lambda t: t[: len(t) // 3]),
        "garbage": _bytes(np.random.default_rng(2).bytes(2048)),
        **SPECIAL,
    }
    cases = []
    for slug, maker in edits.items():
        # Named without its hash: refused for the missing hash at least; with a hash that
        # does not match: refused for that; either way before anything runs.
        cases.append(_file_case(ws, f"dbc/{slug}", "omr.dbc", maker, [
            ("omr-fw", ["config", "check", "{C}"]),
            ("omr-fw", ["sim", "--set", "bus.dbc={F}"]),
            ("omr-fw", ["sim", "--set", "bus.dbc={F}", "--set", "bus.dbc_sha256=" + "0" * 64]),
            ("omr-fw", ["run", "-i", "virtual", "--set", "bus.dbc={F}"])],
            extra={"C": _config_naming_dbc}))
    return cases


def _config_naming_dbc(_ws: Workspace, path: Path) -> None:
    """A configuration that names the DBC case's file (``input-F`` beside it), no hash."""
    path.write_text(f"[bus]\ndbc = '{path.parent / 'input-F'}'\n", encoding="utf-8")


# --------------------------------------------------------------------------- plant, inject


def _plant_cases(ws: Workspace) -> list[Case]:
    bad = {"integration_step_s=1e-12": "[plant]\nintegration_step_s = 1e-12\n",
           "motor_lag_s=nan": "[plant]\nmotor_lag_s = nan\n",
           "wheel_slip=five": "[plant]\nwheel_slip = [0, 0, 0, 0, 0]\n",
           "wheel_radius_scale=-1": "[plant]\nwheel_radius_scale = -1.0\n",
           "max_delta=0": "[plant]\nmax_delta = 0\n",
           "max_delta=big": "[plant]\nmax_delta = 1" + "0" * 400 + "\n",
           "unknown": "[plant]\nmotor_lagg_s = 0.1\n",
           "no-table": "x = 1\n",
           "speed_noise=inf": "[plant]\nspeed_noise_rad_s = inf\n"}
    makers: dict[str, Maker] = {k: _text(v) for k, v in bad.items()}
    makers.update(SPECIAL)
    return [_file_case(ws, f"plant/{slug}", "plant.toml", maker, [
        ("omr-fw", ["sim", "--plant", "{F}"]),
        ("omr-hil", ["plant", "--plant", "{F}"])]) for slug, maker in makers.items()]


#: ``--inject`` strings that name no fault, or a fault with an impossible parameter.
BAD_INJECTIONS = (
    "", ":", "nonsense", "feedback-loss:at", "feedback-loss:at=",
    "feedback-loss:at=nan", "feedback-loss:at=inf", "feedback-loss:at=-1",
    "feedback-loss:at=1e9", "feedback-loss:for=-1", "feedback-loss:for=1e9",
    "feedback-loss:p=2", "feedback-loss:p=-0.1", "feedback-loss:q=1",
    "feedback-loss:at=1,at=2", "wheel-feedback-loss:wheel=0", "wheel-feedback-loss:wheel=5",
    "wheel-feedback-loss:wheel=1.5", "pose-jump:dx=1e308", "pose-jump:dx=nan",
    "pose-stuck:mode=sometimes", "cmd-delay:delay=-1", "cmd-delay:delay=1e9",
    "cmd-replay:lag=-1", "cmd-replay:seen=2", "cmd-corrupt:bits=0", "cmd-corrupt:bits=99",
    "garbage:load=-1", "garbage:load=1e9", "motor-runaway:speed=inf",
    "overrun:late=1e9", "feedback-loss:at=1" + "0" * 400, "x" * 100_000,
)


def _inject_cases(ws: Workspace) -> list[Case]:
    return [_flags_case(ws, f"inject/{i:02d}", [("omr-fw", ["sim", "--inject", text])])
            for i, text in enumerate(BAD_INJECTIONS)]


# --------------------------------------------------------------------------- flags

#: Flags out of range, one command line each (the commands that would open a bus get
#: ``-i virtual``: the flag must be refused before it is opened, or the run ends in the timeout).
#: Paths under ``/dev/null`` can never be created (a parent that is no directory, even as root).
BAD_FLAGS: tuple[tuple[str, list[str]], ...] = (
    ("omr-fw", ["sim", "--seed", "-1"]),
    ("omr-fw", ["sim", "--rate", "20000"]),
    ("omr-fw", ["sim", "--rate", "1e-9"]),
    ("omr-fw", ["sim", "--rate", "nan"]),
    ("omr-fw", ["sim", "--rate", "-100"]),
    ("omr-fw", ["sim", "--plant", "nonsense"]),
    ("omr-fw", ["sim", "--design", "other"]),
    ("omr-fw", ["sim", "--set", "controller.zeta"]),
    ("omr-fw", ["sim", "--set", "=1"]),
    ("omr-fw", ["sim", "--set", "nosuch.key=1"]),
    ("omr-fw", ["sim", "--set", "controller.nosuch=1"]),
    ("omr-fw", ["sim", "--log", "/dev/null/x.blf"]),
    ("omr-fw", ["sim", "--log", "x.unknownformat"]),
    ("omr-fw", ["bake-tables", "--zeta", "nan", "-o", "t.omrt"]),
    ("omr-fw", ["bake-tables", "--zeta", "-1", "-o", "t.omrt"]),
    ("omr-fw", ["bake-tables", "--g", "inf", "-o", "t.omrt"]),
    ("omr-fw", ["bake-tables", "--vmax", "0", "-o", "t.omrt"]),
    ("omr-fw", ["bake-tables", "--rate", "1e-9", "-o", "t.omrt"]),
    ("omr-fw", ["bake-tables", "-o", "/dev/null/t.omrt"]),
    ("omr-fw", ["run", "-i", "virtual", "--duration", "inf"]),
    ("omr-fw", ["run", "-i", "virtual", "--duration", "nan"]),
    ("omr-fw", ["run", "-i", "virtual", "--duration", "-1"]),
    ("omr-fw", ["run", "-i", "virtual", "-b", "0"]),
    ("omr-fw", ["run", "-i", "virtual", "-b", "1" + "0" * 400]),
    ("omr-fw", ["run", "-i", "virtual", "--assume-at-start"]),
    ("omr-fw", ["run", "-i", "nosuchinterface", "-c", "x"]),
    ("omr-fw", ["run", "-i", "virtual", "--set", "pose.source=odometry", "--autostart"]),
    ("omr-fw", ["host", "start", "-i", "virtual", "--repeat", "2", "--interval", "inf"]),
    ("omr-fw", ["host", "hold", "-i", "virtual", "--interval", "inf"]),
    ("omr-fw", ["host", "hold", "-i", "virtual", "--interval", "0"]),
    ("omr-fw", ["host", "hold", "-i", "virtual", "--duration", "nan"]),
    ("omr-fw", ["host", "stop", "-i", "virtual", "--counter", "99"]),
    ("omr-fw", ["safe-stop", "-i", "virtual", "--repeat", "-1"]),
    ("omr-fw", ["safe-stop", "-i", "virtual", "--repeat", "1" + "0" * 400]),
    ("omr-fw", ["tune", "--zetas", "abc"]),
    ("omr-fw", ["tune", "--zetas", "nan"]),
    ("omr-fw", ["tune", "--workers", "-1"]),
    ("omr-fw", ["tune", "--sweep", "nonsense"]),
    ("omr-fw", ["tables", "export", "--csv", "/dev/null/x.csv", "missing.omrt"]),
    ("omr-hil", ["emulate", "-i", "virtual", "--initial-pose", "nan", "0", "0"]),
    ("omr-hil", ["emulate", "-i", "virtual", "--initial-pose", "1e308", "0", "0"]),
    ("omr-hil", ["emulate", "-i", "virtual", "--rate", "0"]),
    ("omr-hil", ["emulate", "-i", "virtual", "--step", "-1"]),
    ("omr-hil", ["emulate", "-i", "virtual", "--duration", "inf"]),
    ("omr-hil", ["emulate", "-i", "virtual", "--seed", "-1"]),
    ("omr-hil", ["slcan", "--initial-pose", "inf", "0", "0"]),
    ("omr-hil", ["slcan", "--dialect", "other"]),
    ("omr-hil", ["soak", "--minutes", "-1"]),
    ("omr-hil", ["soak", "--hours", "inf"]),
    ("omr-hil", ["soak", "--rate", "0", "--minutes", "1"]),
    ("omr-hil", ["plant", "--set", "plant.nosuch=1"]),
)


def _flag_cases(ws: Workspace) -> list[Case]:
    return [_flags_case(ws, f"flags/{i:02d}-{args[0]}", [(tool, args)])
            for i, (tool, args) in enumerate(BAD_FLAGS)]


# --------------------------------------------------------------------------- case building


@dataclass(frozen=True)
class _Runs:
    ws: Workspace
    name: str
    files: dict[str, Maker]
    commands: list[tuple[str, list[str]]]

    def __call__(self) -> Verdict:
        cwd = self.ws.case_dir(self.name)
        paths = {}
        for key, maker in self.files.items():
            path = cwd / f"input-{key}"
            maker(self.ws, path)
            paths[key] = str(path)
        problems = []
        shown = ""
        for tool, template in self.commands:
            args = [_fill(a, paths) for a in template]
            res = run_child(tool, args, cwd)
            why = judge_error_run(res)
            if why:
                line = shell_line(tool, args)
                problems.append(f"{line[:200]}: {why}")
                shown = shown or line
        if problems:
            return Verdict(ok=False, reason="; ".join(problems), runs=len(self.commands),
                           command=shown[:400])
        return Verdict(ok=True, runs=len(self.commands))


def _fill(arg: str, paths: dict[str, str]) -> str:
    """``arg`` with ``{F}``, ``{C}`` (the case's input files) replaced by their paths."""
    for key, path in paths.items():
        arg = arg.replace("{" + key + "}", path)
    return arg


def _file_case(ws: Workspace, name: str, _filename: str, maker: Maker,
               commands: list[tuple[str, list[str]]],
               extra: dict[str, Maker] | None = None) -> Case:
    full = f"{KLASS}/{name}"
    return Case(KLASS, full, _Runs(ws, full, {"F": maker, **(extra or {})}, commands))


def _flags_case(ws: Workspace, name: str, commands: list[tuple[str, list[str]]],
                files: dict[str, Maker] | None = None) -> Case:
    full = f"{KLASS}/{name}"
    return Case(KLASS, full, _Runs(ws, full, files or {}, commands))


#: The cases of ``--quick``: one of each kind of input.
QUICK = (f"{KLASS}/config/timeouts.pose_timeout_s=1e300", f"{KLASS}/config/dev-zero",
         f"{KLASS}/config/fifo", f"{KLASS}/tables/header-deep-json",
         f"{KLASS}/tables/rows-negative-k3", f"{KLASS}/dbc/w1-w2-swapped",
         f"{KLASS}/inject/18", f"{KLASS}/flags/00-sim")


def cases(ws: Workspace, *, quick: bool = False) -> list[Case]:
    """Every bad-input case (``quick``: :data:`QUICK` only)."""
    everything = (_config_file_cases(ws) + _tables_cases(ws) + _dbc_cases(ws)
                  + _plant_cases(ws) + _inject_cases(ws) + _flag_cases(ws))
    if quick:
        return [c for c in everything if c.name in QUICK]
    return everything
