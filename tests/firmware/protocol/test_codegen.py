"""The checked-in codec module is what the generator writes, and the firmware runs it.

cantools checks its generated C the same way: regenerate in memory, compare with the file. The
codec's bit-exactness against cantools is tests/firmware/protocol/test_codec.py (both the checked-in
module and the run-time compilation of the same source).
"""

from __future__ import annotations

import dataclasses
import traceback
from pathlib import Path

import pytest

from omr_fw.config import BusConfig
from omr_fw.protocol import codegen
from omr_fw.protocol.codec import MessageCodec, build_codecs
from omr_fw.protocol.dbc import (
    SHIPPED_DBC_SHA256,
    default_dbc_path,
    file_sha256,
    load_dbc,
    load_dbc_for,
)
from omr_fw.protocol.generated import omr_codec

GENERATED_FILE = Path(omr_codec.__file__).resolve()


def test_checked_in_module_is_what_the_generator_writes() -> None:
    assert GENERATED_FILE == codegen.GENERATED_PATH
    assert GENERATED_FILE.read_text(encoding="utf-8") == codegen.shipped_source(), (
        f"{GENERATED_FILE} is stale or was edited: run `{codegen.WRITE_COMMAND}` and commit it")
    assert omr_codec.DBC_SHA256 == SHIPPED_DBC_SHA256


def test_check_command_fails_on_a_changed_file_naming_the_command(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "codec.py"
    assert codegen.main(["--write", "--output", str(out)]) == 0
    assert codegen.main(["--check", "--output", str(out)]) == 0
    out.write_text(out.read_text(encoding="utf-8").replace("& 16777215", "& 16777214", 1),
                   encoding="utf-8")
    capsys.readouterr()
    assert codegen.main(["--check", "--output", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    assert err.count("\n") == 1
    assert str(out) in err
    assert codegen.WRITE_COMMAND in err
    assert codegen.main(["--check", "--output", str(tmp_path / "missing.py")]) == 1
    assert codegen.WRITE_COMMAND in capsys.readouterr().err


def test_the_shipped_dbc_runs_the_checked_in_functions() -> None:
    codecs = build_codecs(load_dbc())
    assert set(codecs) == set(omr_codec.MESSAGES)
    for name, codec in codecs.items():
        _make_packer, unpack, decode = omr_codec.MESSAGES[name]
        assert codec.decode_checked is decode, name
        assert codec._unpack is unpack, name
        assert codec.pack.__code__.co_filename == omr_codec.__file__, name


def _copy_of_shipped_dbc(tmp_path: Path, edit: bool) -> BusConfig:
    text = default_dbc_path().read_text(encoding="utf-8")
    if edit:   # a comment only: same frames, another file (another hash)
        text = text.replace("omr-fw CAN protocol.", "omr-fw CAN protocol (site copy).", 1)
    path = tmp_path / "site.dbc"
    path.write_text(text, encoding="utf-8")
    return BusConfig(dbc=str(path), dbc_sha256=file_sha256(path))


def test_a_dbc_named_in_the_configuration_is_compiled_at_run_time(tmp_path: Path) -> None:
    bus = _copy_of_shipped_dbc(tmp_path, edit=True)
    assert bus.dbc_sha256 != SHIPPED_DBC_SHA256
    codecs = build_codecs(load_dbc_for(bus))
    shipped = build_codecs(load_dbc())
    for name, codec in codecs.items():
        assert codec.decode_checked is not omr_codec.MESSAGES[name][2]
        assert codec.pack.__code__.co_filename.startswith("<omr-fw codec "), name
        frame = shipped[name].encode([0.0] * len(codec.signals), 5)
        assert codec.encode([0.0] * len(codec.signals), 5) == frame   # same layout, same frame


def test_a_named_copy_with_the_shipped_hash_runs_the_checked_in_functions(
        tmp_path: Path) -> None:
    """The checked-in module is chosen by the DBC's SHA-256, not by where the file lies."""
    bus = _copy_of_shipped_dbc(tmp_path, edit=False)
    codecs = build_codecs(load_dbc_for(bus))
    assert all(c.decode_checked is omr_codec.MESSAGES[n][2] for n, c in codecs.items())


def _last_frame(codec: MessageCodec) -> traceback.FrameSummary:
    with pytest.raises(IndexError) as info:
        codec.pack([], 0, bytearray(codec.length))   # no values: the first read raises
    return traceback.extract_tb(info.value.__traceback__)[-1]


def test_tracebacks_name_the_line_that_raised() -> None:
    db = load_dbc()
    checked_in = _last_frame(build_codecs(db)["MotorCmdA"])
    assert checked_in.filename == omr_codec.__file__
    assert checked_in.line == "v = values[0]"
    runtime = _last_frame(MessageCodec(db.get_message_by_name("MotorCmdA")))
    assert runtime.filename.startswith("<omr-fw codec motor_cmd_a 0x101 ")
    assert runtime.line == "v = values[0]"


def test_dbc_text_reaches_the_source_only_as_harmless_characters() -> None:
    """A hostile name or unit can neither end a docstring nor start a statement."""
    layout = MessageCodec(load_dbc().get_message_by_name("PoseB")).layout
    doc = layout.docs[0]
    evil = '"""\nimport os; os.system("x")\n"""'
    hostile = dataclasses.replace(layout, name='Pose"B\\n', docs=(
        doc._replace(name=evil, unit=evil), *layout.docs[1:]))
    source = codegen.message_source(hostile)
    assert '"""\n' not in source.replace('    """\n', "")   # only the generator's own
    assert "\nimport os" not in source
    assert "\\" not in source
    make_packer, _unpack, _decode = codegen.compile_message(hostile)
    out = bytearray(8)
    make_packer([0])([0.5, 1.0], 3, out)
    assert bytes(out) == bytes(build_codecs(load_dbc())["PoseB"].encode([0.5, 1.0], 3))
