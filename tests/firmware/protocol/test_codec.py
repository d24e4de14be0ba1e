"""The fast codec is bit-exact against cantools over the full signal ranges, and never raises.

Reference for every comparison: cantools ``Message.encode`` (strict) of the clamped physical
values plus cantools' ``apply_profile2_crc``, and ``Message.decode(decode_choices=False)``.
Every shipped message is checked twice: through the checked-in generated module
(``build_codecs`` of the shipped DBC) and through the same source compiled at run time (``<name>
@runtime``, what a DBC named in ``[bus] dbc`` gets); the synthetic messages only at run time.
"""

from __future__ import annotations

import math
from typing import Any

import cantools
import pytest
from cantools.autosar.end_to_end import apply_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from omr_fw.errors import ProtocolError
from omr_fw.protocol.codec import MessageCodec, RxStatus, build_codecs, choice_code
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import CounterCheck, crc8_profile2

DB = load_dbc()
CODECS = build_codecs(DB)
NAMES = sorted(CODECS)

# A synthetic message with what omr.dbc lacks: Motorola signals, an integer factor with an
# offset (cantools' LinearIntegerConversion), an offset on a fractional factor, a narrow range.
MIXED_DBC = '''VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 100 Mixed: 8 A
 SG_ Mixed_CRC : 0|8@1+ (1,0) [0|255] "" B
 SG_ Mixed_Counter : 8|4@1+ (1,0) [0|15] "" B
 SG_ Flag : 12|1@1+ (1,0) [0|1] "" B
 SG_ Temp : 23|12@0- (0.5,-40) [-1064|983.5] "degC" B
 SG_ Gain : 27|10@0+ (4,100) [100|4192] "" B
 SG_ Small : 48|7@1- (0.25,0.125) [-15.875|15.875] "" B
 SG_ Pct : 56|8@1+ (0.5,0) [0|100] "%" B
BA_DEF_ BO_ "E2E_DataIDs" STRING ;
BA_DEF_DEF_ "E2E_DataIDs" "";
BA_ "E2E_DataIDs" BO_ 100 "1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,200";
VAL_ 100 Flag 1 "On" 0 "Off" ;
'''
MIXED_DB: Any = cantools.database.load_string(MIXED_DBC, database_format="dbc", strict=True)
# Intel signals that start and end inside bytes and span several: the generated code's
# whole-word path (byte-aligned ones are read byte by byte).
UNALIGNED_DBC = MIXED_DBC.replace("BO_ 100 Mixed: 8 A", "BO_ 101 Odd: 8 A").split(
    " SG_ Flag")[0].replace("Mixed_", "Odd_") + \
    ''' SG_ Odd_A : 13|11@1+ (0.1,-50) [-50|154.7] "" B
 SG_ Odd_B : 24|21@1- (0.001,0) [-1048.576|1048.575] "" B
 SG_ Odd_C : 45|19@1+ (1,0) [0|524287] "" B
BA_DEF_ BO_ "E2E_DataIDs" STRING ;
BA_DEF_DEF_ "E2E_DataIDs" "";
BA_ "E2E_DataIDs" BO_ 101 "1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,201";
'''
UNALIGNED_DB: Any = cantools.database.load_string(UNALIGNED_DBC, database_format="dbc",
                                                  strict=True)
# A frame shorter than 8 bytes: the generated code's word-and-crc8_profile2 path.
SHORT_DBC = MIXED_DBC.replace("BO_ 100 Mixed: 8 A", "BO_ 102 Short: 5 A").split(
    " SG_ Flag")[0].replace("Mixed_", "Short_") + \
    ''' SG_ Short_A : 12|4@1+ (1,0) [0|15] "" B
 SG_ Short_B : 23|10@0- (0.5,-3) [-259|252.5] "V" B
 SG_ Short_C : 26|4@1+ (2,0) [0|30] "" B
 SG_ Short_D : 33|7@1- (1,0) [-64|63] "" B
BA_DEF_ BO_ "E2E_DataIDs" STRING ;
BA_DEF_DEF_ "E2E_DataIDs" "";
BA_ "E2E_DataIDs" BO_ 102 "9,8,7,6,5,4,3,2,1,0,10,11,12,13,14,202";
'''
SHORT_DB: Any = cantools.database.load_string(SHORT_DBC, database_format="dbc", strict=True)
ALL: dict[str, tuple[Any, MessageCodec]] = {
    **{name: (DB.get_message_by_name(name), CODECS[name]) for name in NAMES},
    **{f"{name}@runtime": (msg, MessageCodec(msg))
       for name, msg in ((n, DB.get_message_by_name(n)) for n in NAMES)},
    "Mixed": (MIXED_DB.get_message_by_name("Mixed"), MessageCodec(MIXED_DB.messages[0])),
    "Odd": (UNALIGNED_DB.get_message_by_name("Odd"), MessageCodec(UNALIGNED_DB.messages[0])),
    "Short": (SHORT_DB.get_message_by_name("Short"), MessageCodec(SHORT_DB.messages[0])),
}


def reference_frame(message: Any, codec: MessageCodec, values: list[float],
                    counter: int) -> bytes:
    """What cantools sends for these values, clamped as our codec promises to clamp them."""
    data: dict[str, float] = {f"{message.name}_CRC": 0, f"{message.name}_Counter": counter}
    for name, v in zip(codec.signals, values, strict=True):
        sig = message.get_signal_by_name(name)
        lo, hi = sig.minimum, sig.maximum
        data[name] = min(max(0.0, lo), hi) if math.isnan(v) else min(max(v, lo), hi)
    payload = message.encode(data, strict=True)
    crc_frame = apply_profile2_crc(payload, codec.data_ids[counter])
    assert crc_frame is not None
    return bytes(crc_frame)


def signal_values(signal: Any) -> st.SearchStrategy[float]:
    """Everything interesting for one signal: the whole range and beyond, ties, the grid."""
    lo, hi, scale, offset = signal.minimum, signal.maximum, signal.scale, signal.offset
    span = hi - lo
    raw_lo, raw_hi = sorted((round((lo - offset) / scale), round((hi - offset) / scale)))
    return st.one_of(
        st.floats(lo - 0.1 * span - 1, hi + 0.1 * span + 1),
        # Exactly half-way between two raw values: cantools rounds half to even.
        st.integers(raw_lo - 1, raw_hi).map(lambda k: (k + 0.5) * scale + offset),
        st.integers(raw_lo, raw_hi).map(lambda k: k * scale + offset),
        st.integers(raw_lo - 2, raw_hi + 2).map(float),
        st.sampled_from([lo, hi, math.nan, math.inf, -math.inf, 0.0, -0.0]),
    )


def message_values(name: str) -> st.SearchStrategy[list[float]]:
    message, codec = ALL[name]
    return st.tuples(*(signal_values(message.get_signal_by_name(s))
                       for s in codec.signals)).map(list)


@pytest.mark.parametrize("name", sorted(ALL))
def test_encode_is_bit_exact_against_cantools(name: str) -> None:
    message, codec = ALL[name]

    @settings(max_examples=150, deadline=None)
    @given(values=message_values(name), counter=st.integers(0, 15))
    def check(values: list[float], counter: int) -> None:
        out = bytearray(codec.length)
        codec.encode_into(values, counter, out)
        assert bytes(out) == reference_frame(message, codec, values, counter)
        assert codec.counter_of(out) == counter

    check()


@pytest.mark.parametrize("name", sorted(ALL))
def test_unpack_is_bit_exact_against_cantools(name: str) -> None:
    message, codec = ALL[name]

    @settings(max_examples=150, deadline=None)
    @given(payload=st.binary(min_size=codec.length, max_size=codec.length))
    def check(payload: bytes) -> None:
        out = codec.new_values()
        status = codec.unpack_into(payload, out)
        expected = message.decode(payload, decode_choices=False)
        raw = message.decode(payload, decode_choices=False, scaling=False)
        assert out == [expected[s] for s in codec.signals]
        in_range = True
        for s in codec.signals:
            sig = message.get_signal_by_name(s)
            if sig.choices:
                in_range &= raw[s] in sig.choices
            else:  # cantools' own range rule (Message._assert_signal_values_valid)
                tol = abs(sig.scale) * 1e-6
                in_range &= sig.minimum - tol <= expected[s] <= sig.maximum + tol
        assert status == (RxStatus.OK if in_range else RxStatus.OUT_OF_RANGE)
        # The same payload with its CRC set, through the full receive path (its own code).
        framed = bytearray(payload)
        framed[0] = crc8_profile2(framed, codec.data_ids[framed[1] & 0x0F])
        out_checked = codec.new_values()
        assert codec.decode_checked_into(framed, CounterCheck(), out_checked) == status
        expected_framed = message.decode(bytes(framed), decode_choices=False)
        assert out_checked == [expected_framed[s] for s in codec.signals]

    check()


@pytest.mark.parametrize("name", sorted(ALL))
def test_decode_of_encode_gives_the_clamped_value_within_half_a_step(name: str) -> None:
    message, codec = ALL[name]

    @settings(max_examples=60, deadline=None)
    @given(values=message_values(name), counter=st.integers(0, 15))
    def check(values: list[float], counter: int) -> None:
        frame = codec.encode(values, counter)
        out = codec.new_values()
        status = codec.decode_into(frame, out)
        expected = RxStatus.OK
        for s, v, got, lo, hi in zip(codec.signals, values, out, codec.minima, codec.maxima,
                                     strict=True):
            sig = message.get_signal_by_name(s)
            want = min(max(0.0 if math.isnan(v) else v, lo), hi)
            assert abs(got - want) <= abs(sig.scale) / 2 * (1 + 1e-9) + 1e-12, s
            if sig.choices and round((want - sig.offset) / sig.scale) not in sig.choices:
                expected = RxStatus.OUT_OF_RANGE
        assert status == expected

    check()


def test_rounding_is_half_to_even_like_cantools() -> None:
    """Fw_Progress has factor 0.5: 0.25 is exactly half-way between raw 0 and 1."""
    codec = CODECS["FwTelemetry"]
    i = codec.index("Fw_Progress")
    raws = []
    for pct in (0.25, 0.75, 1.25, 1.75):
        values = codec.new_values()
        values[i] = pct
        raws.append(codec.encode(values, 0)[6])
    assert raws == [0, 2, 2, 4]  # half-even; half-away-from-zero would give 1, 2, 3, 4


def test_saturation_at_the_limits() -> None:
    codec = CODECS["MotorCmdA"]
    out = codec.new_values()
    codec.decode_into(codec.encode([1e9, -1e9], 0), out)
    assert out == pytest.approx([83.88607, -83.88607], abs=1e-12)
    codec.decode_into(codec.encode([math.inf, -math.inf], 1), out)
    assert out == pytest.approx([83.88607, -83.88607], abs=1e-12)


@pytest.mark.parametrize("make", [
    lambda: build_codecs(load_dbc())["MotorCmdB"],            # the checked-in module
    lambda: MessageCodec(DB.get_message_by_name("MotorCmdB")),  # compiled at run time
], ids=["generated", "runtime"])
def test_nan_encodes_as_zero_and_is_counted(make: Any) -> None:
    codec: MessageCodec = make()
    out = codec.new_values()
    assert codec.decode_into(codec.encode([math.nan, 1.0], 0), out) == RxStatus.OK
    assert out == [0.0, pytest.approx(1.0)]
    assert codec.nonfinite_count == 1


def test_codec_signals_exclude_crc_and_counter_in_dbc_order() -> None:
    assert CODECS["MotorCmdA"].signals == ("W1_SpeedCmd", "W2_SpeedCmd")
    assert CODECS["WheelFb3"].signals == ("W3_Status", "W3_Speed", "W3_Position")
    assert CODECS["FwStatus"].signals == ("Fw_State", "Fw_FaultCode", "Fw_StartRefusal",
                                          "Fw_DbcVersion", "Fw_Tick")
    for name, codec in CODECS.items():
        message = DB.get_message_by_name(name)
        assert codec.frame_id == message.frame_id
        assert codec.length == message.length
        assert len(codec.data_ids) == 16
        assert codec.signals == tuple(s.name for s in message.signals
                                      if s.name not in (f"{name}_CRC", f"{name}_Counter"))


# -- rejections ----------------------------------------------------------------------------


@pytest.mark.parametrize("length", [0, 1, 2, 7, 9, 64])
def test_wrong_length_is_bad_length(length: int) -> None:
    for codec in CODECS.values():
        assert codec.decode_into(bytes(length), codec.new_values()) == RxStatus.BAD_LENGTH


def test_every_single_bit_flip_is_bad_crc() -> None:
    codec = CODECS["WheelFb1"]
    frame = codec.encode([1, 12.5, -1000], 7)
    out = codec.new_values()
    assert codec.decode_into(frame, out) == RxStatus.OK
    for bit in range(64):
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert codec.decode_into(bad, out) == RxStatus.BAD_CRC, bit


def test_a_frame_of_another_message_fails_its_crc() -> None:
    """Same layout, different data IDs: MotorCmdA's payload is not a valid MotorCmdB."""
    a, b = CODECS["MotorCmdA"], CODECS["MotorCmdB"]
    out = b.new_values()
    assert all(b.decode_into(a.encode([0.5, 0.25], c), out) == RxStatus.BAD_CRC
               for c in range(16))


def crc_valid(message: Any, codec: MessageCodec, raw: dict[str, int], counter: int) -> bytes:
    data = {s.name: 0 for s in message.signals} | raw | {f"{message.name}_Counter": counter}
    payload = message.encode(data, scaling=False, strict=False)
    frame = apply_profile2_crc(payload, codec.data_ids[counter])
    assert frame is not None
    return bytes(frame)


def test_out_of_range_values_with_a_good_crc_are_rejected() -> None:
    fb = DB.get_message_by_name("WheelFb2")
    codec = CODECS["WheelFb2"]
    out = codec.new_values()
    # Raw -2^23 is representable but below the DBC minimum -83.88607 rad/s.
    assert codec.decode_into(crc_valid(fb, codec, {"W2_Speed": -(1 << 23)}, 3),
                             out) == RxStatus.OUT_OF_RANGE
    # Status 7 fits the 4-bit field but is not in the value table.
    assert codec.decode_into(crc_valid(fb, codec, {"W2_Status": 7}, 4),
                             out) == RxStatus.OUT_OF_RANGE
    assert codec.decode_into(crc_valid(fb, codec, {"W2_Status": 3}, 5), out) == RxStatus.OK
    host = DB.get_message_by_name("HostCommand")
    hc = CODECS["HostCommand"]
    listed = host.get_signal_by_name("Host_Command").choices
    for code in (0, max(listed) + 1, 255):   # below, just above and far above the table
        assert code not in listed
        assert hc.decode_into(crc_valid(host, hc, {"Host_Command": code}, 0),
                              hc.new_values()) == RxStatus.OUT_OF_RANGE


@settings(max_examples=300, deadline=None)
@given(payload=st.binary(max_size=64))
def test_decode_never_raises_on_any_payload(payload: bytes) -> None:
    for codec in CODECS.values():
        status = codec.decode_into(payload, codec.new_values())
        assert status in (RxStatus.OK, RxStatus.BAD_LENGTH, RxStatus.BAD_CRC,
                          RxStatus.OUT_OF_RANGE)
        assert codec.counter_of(payload) == (payload[1] & 15 if len(payload) >= 2 else -1)


def test_choice_code_reads_the_value_table() -> None:
    assert choice_code(CODECS["HostCommand"], "Host_Command", "EmergencyStop") == 3
    assert choice_code(CODECS["WheelFb1"], "W1_Status", "Enabled") == 1
    with pytest.raises(ProtocolError, match="no value 'Fly'"):
        choice_code(CODECS["HostCommand"], "Host_Command", "Fly")
    with pytest.raises(ProtocolError, match="no payload signal"):
        CODECS["HostCommand"].index("HostCommand_CRC")


# -- what the codec refuses at start-up ----------------------------------------------------


def one_message_dbc(signals: str, extra: str = "", frame_id: int = 100,
                    ids: str = "1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16") -> Any:
    text = f'''VERSION ""
NS_ :
BS_:
BU_: A B
BO_ {frame_id} M: 8 A
{signals}
BA_DEF_ BO_ "E2E_DataIDs" STRING ;
BA_DEF_DEF_ "E2E_DataIDs" "";
BA_ "E2E_DataIDs" BO_ {frame_id} "{ids}";
{extra}
'''
    db: Any = cantools.database.load_string(text, database_format="dbc", strict=True)
    return db.messages[0]


E2E_SIGNALS = (' SG_ M_CRC : 0|8@1+ (1,0) [0|255] "" B\n'
               ' SG_ M_Counter : 8|4@1+ (1,0) [0|15] "" B')


@pytest.mark.parametrize(("signals", "extra", "frame_id", "ids", "match"), [
    (E2E_SIGNALS + '\n SG_ X : 16|32@1- (1,0) [0|0] "" B', "SIG_VALTYPE_ 100 X : 1;", 100,
     None, "float"),
    (' SG_ M_Counter : 8|4@1+ (1,0) [0|15] "" B\n SG_ X : 16|8@1+ (1,0) [0|255] "" B', "", 100,
     None, "no signal M_CRC"),
    (' SG_ M_CRC : 0|8@1+ (1,0) [0|255] "" B\n SG_ M_Counter : 12|4@1+ (1,0) [0|15] "" B',
     "", 100, None, "M_Counter must be"),
    (E2E_SIGNALS + '\n SG_ X : 16|8@1+ (0.5,0) [0.3|10] "" B', "", 100, None,
     "not a multiple"),
    (E2E_SIGNALS + '\n SG_ X : 16|8@1+ (1,0) [0|300] "" B', "", 100, None, "does not fit"),
    (E2E_SIGNALS + '\n SG_ X : 16|8@1+ (1,0) [0|255] "" B', "", 100 | 0x80000000, None,
     "11-bit"),
    (E2E_SIGNALS + '\n SG_ X : 16|8@1+ (1,0) [0|255] "" B', "", 100, "1,2,3", "needs 16"),
    (E2E_SIGNALS + '\n SG_ Mux M : 16|8@1+ (1,0) [0|255] "" B\n'
                   ' SG_ X m0 : 24|8@1+ (1,0) [0|255] "" B', "", 100, None, "multiplexed"),
])
def test_unfit_messages_are_refused_naming_the_message(signals: str, extra: str, frame_id: int,
                                                       ids: str | None, match: str) -> None:
    kwargs = {"ids": ids} if ids else {}
    message = one_message_dbc(signals, extra, frame_id, **kwargs)
    with pytest.raises(ProtocolError, match=match) as info:
        MessageCodec(message)
    assert info.value.where == "DBC message M"
