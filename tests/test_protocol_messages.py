"""Message layouts: sizes, round trips through frames, and refusal of misfits."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.framing import Frame, FrameDecoder, encode_frame
from protocol.messages import (
    FROM_FC,
    MESSAGES,
    SETTINGS_DEFAULTS,
    SETTINGS_LIMITS,
    TO_FC,
    MessageError,
    build_frame,
    build_payload,
    fast_unpacker,
    parse_frame,
    spec_for,
    unpack_debug_out,
)

EXPECTED_SIZES = {
    "v": 0, "V": 10, "a": 1, "A": 17, "d": 1, "D": 66, "b": 27, "E": 6, "H": 2,
    "w": 5, "u": 1, "W": 6, "q": 1, "Q": 63, "s": 63, "S": 27, "t": 6, "R": 0, "f": 2, "F": 20,
    "i": 1, "I": 15, "n": 4, "N": 4,
}  # fmt: skip


def test_every_command_of_protocol_md_is_declared_with_its_size():
    assert {c: s.size for (c, _), s in MESSAGES.items()} == EXPECTED_SIZES


def test_directions_follow_the_command_table():
    to_fc = {c for (c, d) in MESSAGES if d == TO_FC}
    assert to_fc == set("vadbwuqstRfin")
    assert {c for (c, d) in MESSAGES if d == FROM_FC} == set("VADEHWQSFIN")


def test_debugout_is_two_status_bytes_and_32_little_endian_int16():
    analog = [(-1) ** i * (i * 1000 + 7) for i in range(32)]
    payload = build_payload("D", status=[0xA5, 0x5A], analog=analog)
    assert len(payload) == 66
    assert payload[:2] == b"\xa5\x5a"
    assert payload[2:4] == (7).to_bytes(2, "little", signed=True)
    assert payload[4:6] == (-1007).to_bytes(2, "little", signed=True)
    assert unpack_debug_out(payload) == (0xA5, 0x5A, *analog)


def test_label_is_space_padded_to_sixteen_characters():
    payload = build_payload("A", index=3, label="Gyro roll")
    assert payload == b"\x03Gyro roll       "
    (frame,) = FrameDecoder().feed(encode_frame(1, "A", payload))
    assert parse_frame(frame).label == "Gyro roll"


@given(
    st.lists(st.integers(0, 255), min_size=2, max_size=2),
    st.lists(st.integers(-32768, 32767), min_size=32, max_size=32),
)
def test_debugout_round_trips_through_a_frame(status, analog):
    (frame,) = FrameDecoder().feed(build_frame("D", status=status, analog=analog))
    msg = parse_frame(frame, FROM_FC)
    assert list(msg.status) == status and list(msg.analog) == analog


def test_settings_defaults_lie_inside_their_limits_and_round_trip():
    for name, value in SETTINGS_DEFAULTS.items():
        lo, hi = SETTINGS_LIMITS[name]
        assert lo <= value <= hi, name
    (frame,) = FrameDecoder().feed(build_frame("s", SETTINGS_DEFAULTS))
    fields = parse_frame(frame).fields
    assert {k: fields[k] for k in SETTINGS_DEFAULTS} == SETTINGS_DEFAULTS


def test_payload_of_the_wrong_size_is_refused_with_a_reason():
    with pytest.raises(MessageError, match="needs 66 payload bytes"):
        parse_frame(Frame(1, "D", bytes(63)))
    with pytest.raises(MessageError, match="unknown command"):
        parse_frame(Frame(1, "Z", b""))
    with pytest.raises(MessageError, match="unknown command"):
        spec_for("D", TO_FC)
    with pytest.raises(MessageError, match="cannot build"):
        build_payload("d", interval=300)


def test_fast_unpacker_agrees_with_the_construct_layout_for_every_integer_message():
    for (cmd, _), spec in MESSAGES.items():
        try:
            unpacker = fast_unpacker(cmd)
        except TypeError:
            continue  # layouts with text fields have no flat struct form
        assert unpacker.size == spec.size, cmd


def test_vision_estimate_age_is_optional_and_fits_the_old_padding():
    kw = dict(
        sequence=1, flags=1, position_mm=[1, -2, 3], velocity_mm_s=[0, 0, 0],
        attitude_cdeg=[0, 0, 0], target_mm=[0, 0, 0],
    )  # fmt: skip
    old = build_payload("b", **kw)  # a sender that does not know age_ms
    assert old == build_payload("b", age_ms=0, **kw) and len(old) == 27
    new = build_frame("b", age_ms=25, **kw)
    assert len(new) == len(build_frame("b", **kw)) == 42  # the frame did not grow
    from protocol.framing import FrameDecoder

    (frame,) = FrameDecoder().feed(new)
    assert parse_frame(frame).age_ms == 25
