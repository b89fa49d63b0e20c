"""The FlightCtrl board: S.Bus frames through the inverter into USART1, PPM edges into
ICP1, pressure-bias PWM volts, LEDs, BL-Ctrl parameter block and limits."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu
from emulator.devices.blctrl import BlCtrl
from emulator.devices.board import VCC_V, FlightCtrlBoard
from emulator.devices.rc import (
    SBUS_FLAG_FAILSAFE,
    SBUS_FLAG_FRAME_LOST,
    ScriptedSticks,
    decode_sbus_frame,
    encode_sbus_frame,
    us_to_sbus,
)


def _collect_usart1(m: Mcu) -> list[tuple[int, int, int]]:
    got: list[tuple[int, int, int]] = []

    def rx() -> int:
        a = m.UCSR1A
        got.append((m.cycles, a & ((1 << io.FE1) | (1 << io.UPE1) | (1 << io.DOR1)), m.UDR1))
        return 40

    m.set_vector("USART1_RX", rx)
    m.UBRR1 = 24
    m.UCSR1A = 1 << io.U2X1
    m.UCSR1C = (1 << io.UPM11) | (1 << io.USBS1) | (1 << io.UCSZ11) | (1 << io.UCSZ10)
    m.UCSR1B = (1 << io.RXEN1) | (1 << io.RXCIE1)
    m.sei()
    return got


def test_sbus_encode_decode_roundtrip_and_us_mapping():
    counts = [us_to_sbus(1000 + 60 * k) for k in range(16)]
    assert us_to_sbus(1000) == 192 and us_to_sbus(1500) == 992 and us_to_sbus(2000) == 1792
    frame = encode_sbus_frame(counts, SBUS_FLAG_FRAME_LOST)
    assert len(frame) == 25 and frame[0] == 0x0F and frame[24] == 0x00
    assert decode_sbus_frame(frame) == (counts, SBUS_FLAG_FRAME_LOST)


def test_sbus_frames_arrive_every_14ms_with_stick_values_and_lost_flags():
    m = Mcu()
    sticks = ScriptedSticks(keyframes=[(0.0, {2: 1100}), (0.03, {2: 1900})], lost=[(0.05, 1.2)])
    FlightCtrlBoard(m, sticks=sticks, rc="sbus")
    got = _collect_usart1(m)
    m.run_seconds(1.3)
    assert all(err == 0 for _, err, _ in got)
    frames = [bytes(b for _, _, b in got[i : i + 25]) for i in range(0, len(got) - 24, 25)]
    starts = [got[i][0] for i in range(0, len(got) - 24, 25)]
    assert [b - a for a, b in zip(starts, starts[1:], strict=False)] == [280_000] * (
        len(starts) - 1
    )
    decoded = [decode_sbus_frame(f) for f in frames]
    assert decoded[0][0][2] == us_to_sbus(1100) and decoded[0][1] == 0
    assert decoded[3][0][2] == us_to_sbus(1900)  # t = 42 ms
    flags = [fl for _, fl in decoded]
    assert flags[4] & SBUS_FLAG_FRAME_LOST and not flags[4] & SBUS_FLAG_FAILSAFE  # 56 ms
    assert flags[-1] == 0  # link back at 1.2 s
    assert any(fl & SBUS_FLAG_FAILSAFE for fl in flags)  # after 1 s of loss
    assert decoded[4][0][2] == us_to_sbus(1900)  # channels hold during loss


def test_sbus_parity_fault_is_seen_by_the_firmware_side():
    m = Mcu()
    board = FlightCtrlBoard(m, sticks=ScriptedSticks(), rc="sbus")
    board.sbus.corrupt_parity_next = 1
    got = _collect_usart1(m)
    m.run_seconds(0.01)
    assert got[0][1] == 1 << io.UPE1 and all(err == 0 for _, err, _ in got[1:])


def test_ppm_pulse_widths_are_captured_by_icp1():
    m = Mcu()
    us = {k: 1000 + 125 * k for k in range(8)}
    FlightCtrlBoard(m, sticks=ScriptedSticks(initial=us), rc="ppm")
    caps: list[int] = []

    def capt() -> int:
        caps.append(m.ICR1)
        return 30

    m.set_vector("TIMER1_CAPT", capt)
    m.TIMSK1 = 1 << io.ICIE1
    m.TCCR1B = (1 << io.ICNC1) | 2  # falling edge, noise canceller, prescaler 8 (0.4 us)
    m.sei()
    m.run_seconds(0.05)
    widths = [(b - a) & 0xFFFF for a, b in zip(caps, caps[1:], strict=False)]
    # falling edges at cycles t_k (20 per us), captured 4 cycles later in 8-cycle counts
    t = [sum(us[j] * 20 for j in range(k)) for k in range(9)]
    assert widths[:8] == [(t[k + 1] + 4) // 8 - (t[k] + 4) // 8 for k in range(8)]
    assert widths[8] > 3 * 2500  # sync gap


def test_pressure_bias_pwm_gives_filtered_volts_callback():
    m = Mcu()
    board = FlightCtrlBoard(m)
    seen: list[tuple[float, float]] = []
    board.on_bias_volts = lambda a, b, c: seen.append((a, b))
    m.DDRB = (1 << 3) | (1 << 4)
    m.OCR0A = 127
    m.OCR0B = 63
    m.TCCR0A = (1 << io.COM0A1) | (1 << io.COM0B1) | (1 << io.WGM01) | (1 << io.WGM00)
    m.TCCR0B = 1
    assert seen[-1] == (VCC_V * 128 / 256, VCC_V * 64 / 256)


def test_leds_and_buzzer_follow_port_pins():
    m = Mcu()
    board = FlightCtrlBoard(m)
    events: list[tuple[str, bool]] = []
    board.on_indicator = lambda n, on, c: events.append((n, on))
    m.DDRB = 0x03
    m.DDRC = 0x80
    m.PORTB = 0x02
    m.PORTC = 0x80
    m.PORTB = 0x01
    assert events == [
        ("led_green", True),
        ("buzzer", True),
        ("led_green", False),
        ("led_red", True),
    ]
    assert board.led_red and board.buzzer and not board.led_green


def test_blctrl_parameter_block_applies_with_good_checksum_and_nacks_bad():
    dev = BlCtrl(0)
    assert dev.twi_address(False, 0)
    block = [0, 0xC5, 30, 80, 200, 1]
    acks = [dev.twi_write(b, 0) for b in block + [(30 + 80 + 200 + 1) & 0xFF]]
    assert all(acks) and dev.max_setpoint == 200 and dev.param_writes == 1
    dev.twi_stop(0)
    dev.setpoint = 250
    assert dev.effective_setpoint == 200
    dev.twi_address(False, 0)
    acks = [dev.twi_write(b, 0) for b in [0, 0xC5, 1, 2, 3, 4, 99]]
    assert acks[-1] is False and dev.param_writes == 1
    dev.answering = False
    assert not dev.twi_address(True, 0)


def test_scripted_sticks_hold_ramp_and_validate():
    from emulator.chip import iom1284p as io

    s = ScriptedSticks(keyframes=[(1.0, {0: 1000}), (2.0, {0: 2000})], ramp=True)
    assert s.channels_us(0)[0] == 1500  # starts at centre, ramps to 1000 by 1 s
    assert s.channels_us(io.F_CPU)[0] == 1000
    assert s.channels_us(round(1.5 * io.F_CPU))[0] == 1500
    assert s.channels_us(3 * io.F_CPU)[0] == 2000
    held = ScriptedSticks(keyframes=[(1.0, {3: 1200})], lost=[(2.0, 3.0)])
    assert held.channels_us(io.F_CPU - 1)[3] == 1500 and held.channels_us(io.F_CPU)[3] == 1200
    assert held.signal_lost(round(2.5 * io.F_CPU)) and not held.signal_lost(3 * io.F_CPU)
    with pytest.raises(ValueError, match="outside 800..2200"):
        ScriptedSticks(keyframes=[(0.0, {0: 3000})])
    with pytest.raises(ValueError, match="channel 16"):
        ScriptedSticks(keyframes=[(0.0, {16: 1500})])
    with pytest.raises(ValueError, match="time order"):
        ScriptedSticks(keyframes=[(2.0, {0: 1500}), (1.0, {0: 1500})])
    with pytest.raises(ValueError, match="ends before"):
        ScriptedSticks(lost=[(3.0, 2.0)])


def test_board_rejects_bad_configuration():
    with pytest.raises(ValueError, match="rc must be"):
        FlightCtrlBoard(Mcu(), rc="dsm2")
    with pytest.raises(ValueError, match="6 entries"):
        FlightCtrlBoard(Mcu(), motors_present=(True,) * 5)
    with pytest.raises(TypeError, match="callable"):
        FlightCtrlBoard(Mcu()).adc_source = 3.0


def test_absent_blctrl_is_on_the_bus_object_list_but_never_answers():
    m = Mcu()
    board = FlightCtrlBoard(m, motors_present=(True, True, False, True, True, True))
    assert not board.motors[2].twi_address(False, 0)
    assert board.motors[3].twi_address(False, 0)
