"""A small program that loads the emulated chip like the FlightCtrl firmware does.

Information
-----------
Not the firmware: a self-contained load generator for tests and the core benchmark,
using every peripheral at the FlightCtrl's rates:

* TIMER2 CTC 10 kHz tick (prescaler 8, OCR2A = 249) counting milliseconds;
* ADC single conversions restarted from the ADC handler, prescaler 128, cycling the 8
  channels (about 11.9 kHz);
* USART0 at 58,140 baud (UBRR0 = 42, U2X) streaming a 66-byte frame from the UDRE
  handler back to back (full line rate) and receiving host bytes in its RX handler;
* USART1 at 100 kbaud 8E2 receiving S.Bus frames from the board's receiver;
* TWI at 400 kHz: every 128 Hz frame the main program starts a round that writes a
  setpoint to each of the six BL-Ctrls and reads the three telemetry bytes of one of them
  (round robin), driven by the TWI handler status code by status code;
* TIMER3 CTC at 128 Hz (prescaler 8, OCR3A = 19530) starting the main loop, whose
  pieces declare their cycle cost (``MAIN_COST_CYCLES`` per frame), and an EEPROM write
  every 128 frames; the watchdog is kept alive with ``wdr``.

Handler body costs (``COST_*``) are plausible avr-gcc figures, not measurements.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, field
from typing import Any

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu

COST_TICK = 40
COST_ADC = 120
COST_UART_TX = 60
COST_UART_RX = 70
COST_TWI = 90
COST_SBUS_RX = 70
COST_T3 = 30
MAIN_COST_CYCLES = (8_000, 12_000, 6_000, 4_000, 20_000, 15_000, 2_000, 6_000)
"""Declared cost of the 8 main-loop steps (cycles), about 46 % of a 156,250-cycle frame."""
TX_FRAME = bytes([0x23, 0x62, 0x44]) + bytes(range(0x3D, 0x3D + 60)) + b"==\r"
"""A 66-byte stand-in for a DebugOut frame."""
OCR3A_128HZ = 19_530
"""20 MHz / 8 / (19,530 + 1) = 127.99 Hz."""

_BV = [1 << b for b in range(8)]


@dataclass
class TestProgramState:
    """What the program observed (for tests)."""

    ms: int = 0
    ticks: int = 0
    adc_samples: list[int] = field(default_factory=lambda: [0] * 8)
    adc_count: int = 0
    tx_bytes: int = 0
    rx_bytes: bytearray = field(default_factory=bytearray)
    sbus_bytes: int = 0
    sbus_errors: int = 0
    last_sbus_byte: int = 0
    frames: int = 0
    overruns: int = 0
    twi_rounds: int = 0
    twi_status: list[int] = field(default_factory=list)
    telemetry: dict[int, tuple[int, int, int]] = field(default_factory=dict)
    setpoint: int = 0


def make_entry(
    record_twi_status: bool = False, use_wake_on: bool = False
) -> tuple[Any, TestProgramState]:
    """Return ``(entry, state)``: ``entry(mcu)`` is the program's reset vector.

    ``use_wake_on``: wait for the 128 Hz frame with ``yield mcu.wake_on("TIMER3_COMPA")``
    instead of ``while not flag: yield mcu.SLEEP`` (same emulated behaviour, faster)."""
    st = TestProgramState()

    def entry(m: Mcu) -> None:
        tx_index = [0]
        frame_flag = [False]
        busy = [False]
        # TWI round state: motor index, phase
        tw = [0, 0, 0, []]  # motor, phase, telemetry motor, received bytes
        go = _BV[io.TWINT] | _BV[io.TWEN] | _BV[io.TWIE]
        start = go | _BV[io.TWSTA]
        stop = _BV[io.TWINT] | _BV[io.TWEN] | _BV[io.TWSTO]
        ack = go | _BV[io.TWEA]
        adc_go = _BV[io.ADEN] | _BV[io.ADSC] | _BV[io.ADIE] | 7

        def tick() -> int:
            st.ticks += 1
            if st.ticks % 10 == 0:
                st.ms += 1
            return COST_TICK

        def adc() -> int:
            ch = m.ADMUX & 7
            st.adc_samples[ch] = m.ADC
            st.adc_count += 1
            m.ADMUX = (ch + 1) & 7
            m.ADCSRA = adc_go
            return COST_ADC

        def udre() -> int:
            i = tx_index[0]
            m.UDR0 = TX_FRAME[i]
            tx_index[0] = (i + 1) % len(TX_FRAME)
            st.tx_bytes += 1
            return COST_UART_TX

        def rx0() -> int:
            st.rx_bytes.append(m.UDR0)
            return COST_UART_RX

        def rx1() -> int:
            if m.UCSR1A & (_BV[io.FE1] | _BV[io.UPE1] | _BV[io.DOR1]):
                st.sbus_errors += 1
            st.last_sbus_byte = m.UDR1
            st.sbus_bytes += 1
            return COST_SBUS_RX

        def twi() -> int:
            s = m.TWSR & io.TW_STATUS_MASK
            if record_twi_status:
                st.twi_status.append(s)
            motor, phase = tw[0], tw[1]
            if s in (io.TW_START, io.TW_REP_START):
                if phase == 0:
                    m.TWDR = 0x52 + 2 * motor
                else:
                    m.TWDR = 0x53 + 2 * motor
                m.TWCR = go
            elif s == io.TW_MT_SLA_ACK:
                m.TWDR = st.setpoint
                m.TWCR = go
            elif s in (io.TW_MT_DATA_ACK, io.TW_MT_SLA_NACK, io.TW_MT_DATA_NACK):
                if motor == tw[2] and s == io.TW_MT_DATA_ACK:
                    tw[1] = 1  # read telemetry of this motor
                    m.TWCR = start
                else:
                    _next_motor()
            elif s == io.TW_MR_SLA_ACK:
                tw[3] = []
                m.TWCR = ack
            elif s == io.TW_MR_DATA_ACK:
                tw[3].append(m.TWDR)
                m.TWCR = ack if len(tw[3]) < 2 else go
            elif s == io.TW_MR_DATA_NACK:
                tw[3].append(m.TWDR)
                st.telemetry[motor] = tuple(tw[3])  # type: ignore[assignment]
                _next_motor()
            else:  # SLA+R NACK, bus error, anything unexpected: end the round
                m.TWCR = stop
                busy[0] = False
            return COST_TWI

        def _next_motor() -> None:
            tw[1] = 0
            tw[0] += 1
            if tw[0] < 6:
                m.TWCR = start
            else:
                m.TWCR = stop
                busy[0] = False
                st.twi_rounds += 1

        def t3() -> int:
            if frame_flag[0]:
                st.overruns += 1
            frame_flag[0] = True
            return COST_T3

        wait = m.wake_on("TIMER3_COMPA") if use_wake_on else m.SLEEP

        def main() -> Generator[Any, None, None]:
            eeprom_addr = 0
            while True:
                while not frame_flag[0]:
                    yield wait
                yield from MAIN_COST_CYCLES[:6]
                st.setpoint = (st.setpoint + 1) & 0xFF
                yield MAIN_COST_CYCLES[6]
                if not busy[0]:
                    busy[0] = True
                    tw[0], tw[1] = 0, 0
                    tw[2] = st.frames % 6
                    m.TWCR = start
                yield MAIN_COST_CYCLES[7]
                m.UCSR0B = (
                    _BV[io.TXEN0] | _BV[io.RXEN0] | _BV[io.RXCIE0] | _BV[io.UDRIE0]
                )  # keep streaming
                m.wdr()
                st.frames += 1
                if st.frames % 128 == 0 and not m.EECR & _BV[io.EEPE]:
                    m.EEAR = eeprom_addr
                    m.EEDR = st.frames >> 7 & 0xFF
                    m.EECR = _BV[io.EEMPE]
                    m.EECR = _BV[io.EEPE]
                    eeprom_addr = (eeprom_addr + 1) % io.EEPROM_SIZE
                frame_flag[0] = False

        m.set_vector("TIMER2_COMPA", tick)
        m.set_vector("ADC", adc)
        m.set_vector("USART0_UDRE", udre)
        m.set_vector("USART0_RX", rx0)
        m.set_vector("USART1_RX", rx1)
        m.set_vector("TWI", twi)
        m.set_vector("TIMER3_COMPA", t3)
        # pins: LEDs and buzzer outputs
        m.DDRB = _BV[0] | _BV[1]
        m.DDRC = _BV[7]
        # 10 kHz tick
        m.TCCR2A = _BV[io.WGM21]
        m.OCR2A = 249
        m.TIMSK2 = _BV[io.OCIE2A]
        m.TCCR2B = _BV[io.CS21]
        # USART0 57600 (58,140) 8N1
        m.UBRR0 = 42
        m.UCSR0A = _BV[io.U2X0]
        m.UCSR0C = _BV[io.UCSZ01] | _BV[io.UCSZ00]
        m.UCSR0B = _BV[io.TXEN0] | _BV[io.RXEN0] | _BV[io.RXCIE0] | _BV[io.UDRIE0]
        # USART1 S.Bus 100k 8E2
        m.UBRR1 = 24
        m.UCSR1A = _BV[io.U2X1]
        m.UCSR1C = _BV[io.UPM11] | _BV[io.USBS1] | _BV[io.UCSZ11] | _BV[io.UCSZ10]
        m.UCSR1B = _BV[io.RXEN1] | _BV[io.RXCIE1]
        # TWI 400 kHz
        m.TWBR = 17
        # watchdog 0.5 s
        m.WDTCSR = _BV[io.WDCE] | _BV[io.WDE]
        m.WDTCSR = _BV[io.WDE] | _BV[io.WDP2] | _BV[io.WDP0]
        # 128 Hz
        m.OCR3A = OCR3A_128HZ
        m.TIMSK3 = _BV[io.OCIE3A]
        m.TCCR3B = _BV[io.WGM32] | _BV[io.CS31]
        # ADC
        m.ADMUX = 0
        m.ADCSRA = adc_go
        m.sei()
        m.run_main(main())

    return entry, st
