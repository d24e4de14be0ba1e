"""Fuzzing the command lines and the file parsers: one ``error:`` line or success, nothing else.

Hypothesis draws argument vectors for ``omr-fw`` and ``omr-hil`` (sub-commands, flags, values
from a list of troublemakers: NaN, infinities, 10^400, negative and huge numbers, empty and
odd strings; configuration keys of the schema with such values) and the bytes of the files they
read (random bytes, and valid tables, configuration and DBC files with bytes changed, cut or
inserted, headers with fields replaced). Each case runs ``main`` in-process and must end in an
integer exit code; a failure must end stderr with an ``error:`` line; only argparse's
``SystemExit(2)`` may leave ``main``.

What would run for long once the arguments are accepted (a bake, a simulated mission, the
firmware's loop, a bus) is replaced by :class:`Accepted`, raised where the work would begin:
these tests are about refusing bad input, the work itself is tested elsewhere.

Deterministic: ``derandomize=True`` and no example database, a fixed number of examples each.
"""

from __future__ import annotations

import dataclasses
import json
import typing
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil import cli as hil_cli
from hil.plant_config import PlantConfig, validate_plant
from omr_fw import cli as fw_cli
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.config_check import safety_problems
from omr_fw.errors import ConfigError
from omr_fw.protocol.dbc import default_dbc_path, load_dbc, source_cycles
from omr_fw.tables import _CRC, _PREAMBLE, FORMAT_VERSION, MAGIC, tables_to_bytes
from tests.support.dbc_text import without_message

FUZZ = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])


class Accepted(Exception):  # noqa: N818 (a signal, not an error)
    """Raised where an accepted command would start its long work."""


@pytest.fixture
def accept_at_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Replace the long work of every command by raising :class:`Accepted`."""
    import hil.commands._realtime
    import hil.commands.slcan
    import hil.compare
    import hil.sil
    import omr_fw.bake
    import omr_fw.commands.host
    import omr_fw.commands.run
    import omr_fw.runtime.firmware

    def accepted(*_args: Any, **_kwargs: Any) -> Any:
        raise Accepted

    for module, name in ((omr_fw.bake, "bake"), (omr_fw.bake, "bake_report"),
                         (hil.sil, "run_sil"), (hil.compare, "compare"),
                         (omr_fw.runtime.firmware, "Firmware"),
                         (omr_fw.commands.run, "_loop"),
                         (omr_fw.commands.host, "open_settings"),
                         (hil.commands._realtime, "serve"),
                         (hil.commands.slcan, "SlcanPtyBus")):
        monkeypatch.setattr(module, name, accepted)


def run_main(main: Callable[[list[str]], int], argv: list[str],
             capsys: pytest.CaptureFixture[str], tally: dict[str, int]) -> None:
    """Run ``main(argv)``; assert the outcome is an exit code with the project's error line.

    ``tally`` counts the outcomes (accepted, ok, refused), so a test can check that its
    examples reached both sides of the checks.
    """
    try:
        code: object = main(argv)
    except Accepted:
        capsys.readouterr()
        tally["accepted"] = tally.get("accepted", 0) + 1
        return
    except SystemExit as exc:             # argparse: usage errors, --help, --version
        code = exc.code if exc.code is not None else 0
        assert code in (0, 2), (argv, code)
    err = capsys.readouterr().err
    assert isinstance(code, int), (argv, code)
    assert "Traceback" not in err, (argv, err)
    outcome = "ok" if code == 0 else "refused"
    tally[outcome] = tally.get(outcome, 0) + 1
    if code != 0:
        lines = err.strip().splitlines()
        assert lines, (argv, code)
        assert lines[-1].startswith("error: "), (argv, code, err)


# --------------------------------------------------------------------------- values and keys

TROUBLE = ["nan", "inf", "-inf", "-1", "0", "-0", "1e308", "-1e308", "1e-12", "1e-9",
           "1" + "0" * 400, "9" * 5000, "4611686018427387904", "", " ", "abc", "0x10", "1e5",
           "20000", "65535", "99", "[" * 3000 + "]" * 3000, "[1, 2]", '"x"', "true", "{a=1}",
           "1.5", "2", "\x00", "é", "-5"]
numbers = st.one_of(
    st.sampled_from(TROUBLE),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2**70), 2**70).map(str),
    st.text(max_size=12).filter(lambda t: "\x00" not in t),
)


def _leaf_keys(cls: type[Any], prefix: str = "") -> list[str]:
    hints = typing.get_type_hints(cls)
    out: list[str] = []
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(hints[f.name]):
            out.extend(_leaf_keys(hints[f.name], key))
        else:
            out.append(key)
    return out


KEYS = _leaf_keys(Config) + [f"plant.{k}" for k in _leaf_keys(PlantConfig)] + [
    "nosuch.key", "controller", "a.b.c.d", "plant.nosuch", "unsafe.allow"]
overrides = st.lists(st.tuples(st.sampled_from(KEYS), numbers).map(
    lambda kv: ["--set", f"{kv[0]}={kv[1]}"]), max_size=3).map(
    lambda items: [a for item in items for a in item])

FAULTS = ["pose-jump", "pose-loss", "cmd-delay", "motor-runaway", "wheel-slip", "overrun",
          "nosuch"]
injections = st.tuples(st.sampled_from(FAULTS), st.lists(st.tuples(
    st.sampled_from(["at", "for", "dx", "dy", "dphi", "p", "delay", "speed", "wheel", "late",
                     "slip", "zz"]), numbers), max_size=3)).map(
    lambda t: t[0] + (":" + ",".join(f"{k}={v}" for k, v in t[1]) if t[1] else ""))


def flag(name: str, values: st.SearchStrategy[str] = numbers) -> st.SearchStrategy[list[str]]:
    """``NAME=VALUE`` in a quarter of the examples (so that some get past every check)."""
    return st.one_of(st.just([]), st.just([]), st.just([]), values.map(lambda v: [f"{name}={v}"]))


V = ["-i", "virtual", "-c", "fuzz-cli"]


def fw_argv(tables: str) -> st.SearchStrategy[list[str]]:
    """Argument vectors for ``omr-fw``: a command, its flags, some of them troublemakers."""
    def join(*parts: st.SearchStrategy[list[str]]) -> st.SearchStrategy[list[str]]:
        return st.tuples(*parts).map(lambda ps: [a for p in ps for a in p])

    return st.one_of(
        join(st.just(["config", "show"]), overrides),
        join(st.just(["bake-tables", "-o", "/nonexistent/t.omrt"]), flag("--rate"),
             flag("--zeta"), flag("--g"), flag("--vmax"), overrides),
        join(st.just(["sim"]), flag("--rate"), flag("--seed"),
             st.lists(injections.map(lambda i: [f"--inject={i}"]), max_size=2).map(
                 lambda xs: [a for x in xs for a in x]),
             st.sampled_from([[], ["--design", "improved"], ["--compare"], ["--list-faults"],
                              ["--tables", tables], ["--plant", "ideal"], ["--json"]]),
             overrides),
        join(st.just(["run", *V, "--tables", tables]), flag("--duration"), overrides),
        join(st.sampled_from([["host", "start"], ["host", "estop"], ["host", "watch"]]),
             st.just(V), flag("--interval"), flag("--counter"), flag("--repeat"),
             flag("--timeout"), flag("--count")),
        join(st.sampled_from([["tables", "info"], ["tables", "export"]]),
             st.sampled_from([[tables], ["/nonexistent"], ["/dev/null"]])),
        st.lists(st.sampled_from(["sim", "run", "--rate", "config", "check", "--set", "-o",
                                  "tables", "info", "host", "x", "--", "-h"]), max_size=4),
    )


def hil_argv() -> st.SearchStrategy[list[str]]:
    """Argument vectors for ``omr-hil``."""
    return st.tuples(
        st.sampled_from([["emulate", *V], ["slcan"], ["plant"], ["plant", "--list"]]),
        flag("--rate"), flag("--seed"), flag("--duration"), flag("--step"),
        st.one_of(st.just([]), st.lists(numbers, min_size=3, max_size=3).map(
            lambda xs: ["--initial-pose", *[f"{x}" for x in xs]])),
        overrides,
    ).map(lambda ps: [a for p in ps for a in p])


@pytest.fixture(scope="module")
def tables_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fuzz") / "t10.omrt"
    path.write_bytes(tables_to_bytes(bake(load_config(None, ["controller.rate_hz=10"]))))
    return path


def test_fuzz_omr_fw_arguments(tables_file: Path, accept_at_work: None,
                               capsys: pytest.CaptureFixture[str]) -> None:
    @FUZZ
    @given(argv=fw_argv(str(tables_file)))
    def one(argv: list[str]) -> None:
        if "--interval" in " ".join(argv):          # never sleep between frames in a test
            argv = [a for a in argv if not a.startswith("--repeat")] + ["--repeat=1"]
        run_main(fw_cli.main, argv, capsys, tally)

    tally: dict[str, int] = {}
    one()
    assert tally.get("refused", 0) > 20, tally
    assert tally.get("accepted", 0) + tally.get("ok", 0) > 5, tally


def test_fuzz_omr_hil_arguments(accept_at_work: None,
                                capsys: pytest.CaptureFixture[str]) -> None:
    @FUZZ
    @given(argv=hil_argv())
    def one(argv: list[str]) -> None:
        run_main(hil_cli.main, argv, capsys, tally)

    tally: dict[str, int] = {}
    one()
    assert tally.get("refused", 0) > 20, tally
    assert tally.get("accepted", 0) + tally.get("ok", 0) > 5, tally


# --------------------------------------------------------------------------- file bytes


def mutated(base: bytes) -> st.SearchStrategy[bytes]:
    """``base`` with a few bytes changed, a piece cut out or random bytes inserted."""
    n = len(base)

    def apply(ops: list[tuple[int, int, bytes]]) -> bytes:
        data = bytearray(base)
        for kind, where, blob in ops:
            pos = where % max(1, len(data))
            if kind == 0:
                data[pos:pos + len(blob)] = blob
            elif kind == 1:
                del data[pos:pos + len(blob) * 8 + 1]
            else:
                data[pos:pos] = blob
        return bytes(data)

    return st.one_of(
        st.lists(st.tuples(st.integers(0, 2), st.integers(0, max(0, n - 1)),
                           st.binary(min_size=1, max_size=16)), min_size=1, max_size=4).map(apply),
        st.integers(0, n).map(lambda k: base[:k]),
    )


JSON = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) |
                    st.integers(-(10**400), 10**400) | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) |
                    st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=6)


def header_image(header: dict[str, Any], data: bytes) -> bytes:
    """A tables image with this header and data, its sizes and CRC consistent."""
    text = json.dumps(header).encode()
    head = text + b" " * (-(_PREAMBLE.size + len(text)) % 16)
    body = _PREAMBLE.pack(MAGIC, FORMAT_VERSION, len(head)) + head + data
    return body + _CRC.pack(zlib.crc32(body))


def raw_header_image(text: bytes) -> bytes:
    """A tables image with this header text and no data, its sizes and CRC consistent."""
    head = text + b" " * (-(_PREAMBLE.size + len(text)) % 16)
    body = _PREAMBLE.pack(MAGIC, FORMAT_VERSION, len(head)) + head
    return body + _CRC.pack(zlib.crc32(body))


def test_fuzz_tables_files(tables_file: Path, tmp_path: Path, accept_at_work: None,
                           capsys: pytest.CaptureFixture[str]) -> None:
    good = tables_file.read_bytes()
    from omr_fw.tables import read_tables

    base = read_tables(tables_file)
    data = base.data.astype("<f4").tobytes()
    # a field replaced by any JSON value, or by a troublemaker of the wrong type
    values = st.one_of(JSON, st.sampled_from(["abc", None, [1], {"a": 1}, 10**400, True]))
    headers = st.tuples(st.sampled_from(sorted(base.header)), values).map(
        lambda kv: header_image({**base.header, kv[0]: kv[1]}, data))
    nested = st.integers(1, 100_000).map(
        lambda n: raw_header_image(b"[" * n + b"]" * n))
    path = tmp_path / "fuzz.omrt"

    @FUZZ
    @given(image=st.one_of(st.just(good), st.binary(max_size=512), mutated(good), headers,
                           headers, nested),
           command=st.sampled_from(["info", "sim", "run"]))
    def one(image: bytes, command: str) -> None:
        path.write_bytes(image)
        argv = {"info": ["tables", "info", str(path)],
                "sim": ["sim", "--rate", "10", "--tables", str(path)],
                "run": ["run", *V, "--set", "controller.rate_hz=10", "--tables", str(path)]}
        run_main(fw_cli.main, argv[command], capsys, tally)

    tally: dict[str, int] = {}
    one()
    assert tally.get("refused", 0) > 20, tally
    assert tally.get("accepted", 0) + tally.get("ok", 0) > 2, tally


CONFIG_TEXT = (b'[controller]\nrate_hz = 10.0\nzeta = 0.5\n[timeouts]\npose_timeout_s = 0.2\n'
               b'[trajectory]\ncontrol_points_m = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]\n'
               b'[runtime]\nrealtime_priority = 10\ncpu_affinity = [0, 1]\n'
               b'[unsafe]\nallow = ["pose.max_age_s"]\n')
PLANT_TEXT = b"[plant]\nmotor_lag_s = 0.05\nwheel_slip = [0.0, 0.1, 0.0, 0.0]\n"


#: TOML values of every kind of trouble: nesting, integers beyond floats and beyond int(),
#: wrong types, values beyond bounds.
TOML_TROUBLE = ["[" * 3000 + "]" * 3000, "{a = " * 2000 + "1" + "}" * 2000, "1" + "0" * 400,
                "-1" + "0" * 400, "9" * 5000, "nan", "inf", "-inf", "1e308", "-1", "0",
                "1e-12", "4611686018427387904", '"x"', "true", "[]", "[[0, 0]]", "1e5", "99",
                "65535", "20000"]
#: Documents of one key set to a troublemaker, for every key of the schemas.
toml_docs = st.tuples(st.sampled_from(KEYS), st.sampled_from(TOML_TROUBLE)).map(
    lambda kv: f"[{kv[0].rpartition('.')[0]}]\n{kv[0].rpartition('.')[2]} = {kv[1]}\n"
    .encode() if "." in kv[0] else f"{kv[0]} = {kv[1]}\n".encode())


def test_fuzz_configuration_and_plant_files(tmp_path: Path, accept_at_work: None,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "fuzz.toml"

    @FUZZ
    @given(text=st.one_of(st.binary(max_size=256), mutated(CONFIG_TEXT), mutated(PLANT_TEXT),
                          toml_docs, toml_docs),
           argv=st.sampled_from([["config", "check", "{}"], ["config", "show", "--config", "{}"],
                                 ["sim", "--rate", "10", "--plant", "{}"],
                                 ["sim", "--config", "{}"]]))
    def one(text: bytes, argv: list[str]) -> None:
        path.write_bytes(text)
        run_main(fw_cli.main, [a.replace("{}", str(path)) for a in argv], capsys, tally)

    tally: dict[str, int] = {}
    one()
    assert tally.get("refused", 0) > 20, tally
    assert tally.get("accepted", 0) + tally.get("ok", 0) > 2, tally


def test_fuzz_dbc_files(tmp_path: Path) -> None:
    from omr_fw.errors import ProtocolError

    good = default_dbc_path().read_bytes()
    text = good.decode("cp1252")
    ids = [int(line.split()[1]) for line in text.splitlines() if line.startswith("BO_ ")]
    path = tmp_path / "fuzz.dbc"
    # a message taken out, or a cycle time changed: the DBC loads, its users must refuse it
    edited = st.one_of(
        st.sampled_from(ids).map(lambda fid: without_message(text, fid).encode("cp1252")),
        st.tuples(st.sampled_from(ids), st.sampled_from([1, 65535, 5000])).map(
            lambda t: text.replace(f'BA_ "GenMsgCycleTime" BO_ {t[0]} ',
                                   f'BA_ "GenMsgCycleTime" BO_ {t[0]} {t[1]};\n//').encode()))

    @settings(FUZZ, max_examples=60)
    @given(image=st.one_of(st.binary(max_size=256), mutated(good), edited))
    def one(image: bytes) -> None:
        path.write_bytes(image)
        load_dbc.cache_clear()
        where: str | None = str(path)
        try:
            db = load_dbc(str(path))
            safety_problems(Config(), source_cycles(db))
            validate_plant(PlantConfig(), 100.0, cfg=Config(), db=db)
        except ProtocolError as exc:
            where = str(exc.where) if exc.where in (str(path), "DBC") else None
        except ConfigError as exc:
            where = exc.where
        finally:
            load_dbc.cache_clear()
        assert where is not None

    one()
