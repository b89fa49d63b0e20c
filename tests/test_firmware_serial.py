"""The MK serial unit alone: one decoding pass per delimited frame, and the requests it returns."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware import costs, mk_serial, modes
from firmware.mk_serial import MkSerial, Request
from firmware.modes import Modes
from firmware.timing import Timing
from firmware.uart import RX_FRAME_MAX, Uart
from protocol.framing import Frame, FrameDecoder, encode_frame
from protocol.messages import build_frame, build_payload


def make_serial() -> tuple[MkSerial, list[str]]:
    """A serial unit over its real neighbours (no chip: nothing here touches a register)."""
    timing = Timing(None)
    log: list[str] = []
    return MkSerial(Uart(None, timing), timing, Modes(timing), log.append), log


def delimited(raw: bytes) -> bytes:
    """``raw`` as the receive handler hands it on: '#', no '#' or '\\r' inside, '\\r'."""
    body = bytes(b for b in raw[1:] if b not in (0x23, 0x0D))
    return (b"#" + body)[: RX_FRAME_MAX - 1] + b"\r"


@st.composite
def frames(draw: st.DrawFn) -> bytes:
    address = draw(st.integers(0, 25))
    command = draw(st.sampled_from("abdqstvwRVDxZ"))
    payload = draw(st.binary(max_size=30))
    raw = bytearray(encode_frame(address, command, payload)[:-1])
    for _ in range(draw(st.integers(0, 2))):  # corrupt a few bytes, drop or add some
        kind = draw(st.integers(0, 2))
        pos = draw(st.integers(0, len(raw)))
        if kind == 0 and pos < len(raw):
            raw[pos] = draw(st.integers(0, 255))
        elif kind == 1 and pos < len(raw):
            del raw[pos]
        else:
            raw.insert(pos, draw(st.integers(0, 255)))
    return delimited(bytes(raw) if raw[:1] == b"#" else b"#" + bytes(raw))


@given(frames())
def test_decoder_accepts_exactly_what_the_protocol_decoder_accepts(raw: bytes):
    ser, _ = make_serial()
    ref = FrameDecoder("mk", max_frame_bytes=RX_FRAME_MAX)
    want = ref.feed(raw)
    got = ser._decode(raw)
    assert (got,) == tuple(want) if want else got is None
    assert ser.checksum_errors == ref.counters.checksum_errors
    assert ser.malformed == ref.counters.malformed
    assert ref.counters.truncated == ref.counters.overlong == 0  # the handler cut those


def test_receive_charges_the_bytes_and_the_dispatch_of_a_decoded_frame():
    ser, _ = make_serial()
    good = build_frame("v", address=1)
    assert ser.receive(good)[0] == costs.COST_STEP1_PER_BYTE * len(good) + (
        costs.COST_STEP1_COMMAND
    )
    bad = good[:-2] + bytes([good[-2] ^ 1]) + b"\r"
    assert ser.receive(bad) == (costs.COST_STEP1_PER_BYTE * len(bad), None)
    assert ser.checksum_errors == 1 and ser.errors() == 1


def request(ser: MkSerial, command: str, address: int = 1, **fields: object) -> Request | None:
    return ser.receive(build_frame(command, address=address, **fields))[1]


def test_commands_that_need_the_firmware_come_back_as_requests():
    ser, _ = make_serial()
    assert request(ser, "v").kind == mk_serial.REQ_VERSION
    assert request(ser, "v", address=0).kind == mk_serial.REQ_VERSION
    assert request(ser, "q", index=0).kind == mk_serial.REQ_SETTINGS_READ
    assert request(ser, "R").kind == mk_serial.REQ_RESET
    t = request(ser, "t", setpoint=[1, 2, 3, 4, 5, 6])
    assert t.kind == mk_serial.REQ_MOTOR_TEST and t.setpoints == [1, 2, 3, 4, 5, 6]
    w = request(
        ser, "w", motor=2, current_limit_a=20, temperature_limit_c=80, max_setpoint=200, bitconfig=0
    )
    assert w.kind == mk_serial.REQ_BLCTRL_PARAMS and w.motor == 2 and w.params[0] == 2
    b = request(
        ser,
        "b",
        sequence=1,
        flags=1,
        position_mm=[100, -200, -50],
        velocity_mm_s=[0, 0, 0],
        attitude_cdeg=[0, 0, 0],
        target_mm=[0, 0, -1000],
        age_ms=0,
    )
    assert b.kind == mk_serial.REQ_VISION
    assert (b.vision.flags, b.vision.position_mm, b.vision.target_mm) == (
        1,
        [100, -200, -50],
        [0, 0, -1000],
    )
    assert ser.frames_ok == 7 and ser.answers == [] and ser.errors() == 0


def test_commands_the_unit_answers_itself_return_no_request():
    ser, _ = make_serial()
    assert request(ser, "a", index=3) is None
    assert request(ser, "d", interval=10) is None and ser.debug_interval_ms == 100
    assert request(ser, "a", index=40) is None  # no such label: refused
    assert request(ser, "q", index=1) is None  # only the active block
    assert request(ser, "a", address=2, index=0) is None  # for the NaviCtrl
    assert request(ser, "a", address=0, index=0) is None  # address 0 takes only 'v'
    assert [c for c, _ in ser.answers] == ["A"]
    assert (ser.invalid, ser.not_for_us) == (2, 2)


@pytest.mark.parametrize("mode", [modes.MODE_RUNNING, modes.MODE_STARTING])
def test_commands_refused_while_the_motors_run(mode: int):
    ser, log = make_serial()
    ser.modes.mode = mode
    assert request(ser, "t", setpoint=[9] * 6) is None
    assert request(ser, "R") is None
    w = request(
        ser, "w", motor=0, current_limit_a=1, temperature_limit_c=1, max_setpoint=1, bitconfig=0
    )
    assert w is None
    assert ser.answers[-1][0] == "W" and ser.answers[-1][1][0] == mk_serial.BLCTRL_REFUSED_RUNNING
    assert ser.invalid == 2


def test_answers_carry_what_the_main_loop_passes_in():
    ser, _ = make_serial()
    ser.answer_version([1, 2, 3, 4, 5])
    ser.answer_status(True, True, 1234)
    ser.answer_blctrl(mk_serial.BLCTRL_NACK, b"\x01\x02\x03\x04\x05")
    cmds = [c for c, _ in ser.answers]
    assert cmds == ["V", "E", "W"]
    assert ser.answers[0][1][5:10] == bytes([1, 2, 3, 4, 5])
    expect_e = build_payload("E", mode=0, requests=1 | 2 | 8, altitude_setpoint_mm=1234, sequence=1)
    assert ser.answers[1][1] == expect_e
    version = build_payload(
        "V",
        sw_major=0,
        sw_minor=1,
        proto_major=11,
        proto_minor=0,
        sw_patch=0,
        hardware_error=[1, 2, 3, 4, 5],
    )
    cost, frame = ser.output(lambda: b"")
    assert frame == encode_frame(1, "V", version)
    assert cost == costs.COST_STEP8_FRAME_BASE + costs.COST_STEP8_PER_PAYLOAD_BYTE * len(version)


def test_decoded_frame_is_the_protocol_frame():
    ser, _ = make_serial()
    raw = encode_frame(1, "b", bytes(range(26)))
    assert ser._decode(raw) == Frame(1, "b", bytes(range(26)) + b"\x00")


def test_nav_request_carries_transit_speeds_and_refuses_out_of_range_ones():
    ser, _ = make_serial()
    ok = request(ser, "n", transit_xy_mm_s=1500, transit_z_mm_s=0)
    assert ok.kind == mk_serial.REQ_NAV and ok.nav == [1500, 0]
    for xy, z in ((49, 500), (1000, mk_serial.NAV_SPEED_MAX_MM_S + 1)):
        bad = request(ser, "n", transit_xy_mm_s=xy, transit_z_mm_s=z)
        assert bad.kind == mk_serial.REQ_NAV and bad.nav == []  # answered, not adopted
    assert ser.invalid == 2
    ser.answer_nav(1500, 0)
    assert ser.answers[-1] == ("N", build_payload("N", transit_xy_mm_s=1500, transit_z_mm_s=0))
