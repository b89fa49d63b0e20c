"""USART: frame timing from UBRR / U2X, UDRE / TXC / RXC, the 2-byte FIFO and DOR,
parity and framing errors at the bit level."""

from __future__ import annotations

import pytest

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu
from emulator.chip.timers import UnsupportedMode
from emulator.chip.usart import frame_bits


def _usart0_57600(m: Mcu) -> None:
    m.UBRR0 = 42
    m.UCSR0A = 1 << io.U2X0
    m.UCSR0C = (1 << io.UCSZ01) | (1 << io.UCSZ00)  # 8N1
    m.UCSR0B = (1 << io.TXEN0) | (1 << io.RXEN0)


def test_ubrr42_u2x_byte_takes_3440_cycles_and_reaches_sink_at_stop_bit_end():
    m = Mcu()
    _usart0_57600(m)
    got: list[tuple[int, int]] = []
    m.usart0.tx_observers.append(lambda b: got.append((m.cycles, b)))
    assert m.usart0.bit_cycles() == 344
    assert round(m.usart0.baud()) == 58140
    m.UDR0 = 0x41
    m.UDR0 = 0x42  # buffered behind the first
    assert not m.UCSR0A & (1 << io.UDRE0)
    m.run_for(3439)
    assert got == []
    m.run_for(1)
    assert got == [(3440, 0x41)]
    assert m.UCSR0A & (1 << io.UDRE0)
    assert not m.UCSR0A & (1 << io.TXC0)
    m.run_for(3440)
    assert got[1] == (6880, 0x42)
    assert m.UCSR0A & (1 << io.TXC0)


def test_udre_interrupt_streams_bytes_back_to_back_at_line_rate():
    m = Mcu()
    _usart0_57600(m)
    data = list(b"#bA==\r")
    sent: list[int] = []
    m.usart0.tx_observers.append(lambda b: sent.append(m.cycles))

    def udre() -> int:
        if data:
            m.UDR0 = data.pop(0)
        else:
            m.UCSR0B = (1 << io.TXEN0) | (1 << io.RXEN0)  # UDRIE off
        return 40

    m.set_vector("USART0_UDRE", udre)
    m.sei()
    m.UCSR0B = (1 << io.TXEN0) | (1 << io.RXEN0) | (1 << io.UDRIE0)
    m.run_for(10 * 3440)
    assert len(sent) == 6
    # the first byte starts when the first interrupt is dispatched (1 cycle after sei)
    assert [b - a for a, b in zip(sent, sent[1:], strict=False)] == [3440] * 5


def test_received_byte_sets_rxc_and_interrupt_reads_it():
    m = Mcu()
    _usart0_57600(m)
    got: list[tuple[int, int]] = []

    def rx() -> int:
        got.append((m.cycles, m.UDR0))
        return 30

    m.set_vector("USART0_RX", rx)
    m.UCSR0B = (1 << io.TXEN0) | (1 << io.RXEN0) | (1 << io.RXCIE0)
    m.sei()
    m.usart0.host_write(b"ab")
    m.run_for(3 * 3440)
    # complete at the centre of the stop bit: 9.5 bit times after the start bit
    assert got == [(3268, ord("a")), (3440 + 3268, ord("b"))]
    assert not m.UCSR0A & (1 << io.RXC0)


def test_overrun_sets_dor_and_loses_the_byte_when_program_does_not_read():
    m = Mcu()
    _usart0_57600(m)
    m.usart0.host_write(b"ABCD")  # never read while arriving
    m.run_for(4 * 3440)
    a = m.UCSR0A
    assert a & (1 << io.RXC0) and not a & (1 << io.DOR0)
    assert ord("A") == m.UDR0
    assert ord("B") == m.UDR0
    # C waited in the shift register and was lost when D's start bit arrived
    assert m.UCSR0A & (1 << io.DOR0)
    assert ord("D") == m.UDR0
    assert not m.UCSR0A & (1 << io.RXC0)
    assert m.usart0.overruns == 1


def _sbus_usart1(m: Mcu) -> None:
    m.UBRR1 = 24  # U2X: 8 * (24 + 1) = 200 cycles per bit = 100 kbaud
    m.UCSR1A = 1 << io.U2X1
    m.UCSR1C = (1 << io.UPM11) | (1 << io.USBS1) | (1 << io.UCSZ11) | (1 << io.UCSZ10)  # 8E2
    m.UCSR1B = 1 << io.RXEN1


def test_sbus_8e2_parity_error_is_flagged_for_that_byte_only():
    m = Mcu()
    _sbus_usart1(m)
    assert m.usart1.bit_cycles() == 200  # 100 kbaud
    good = frame_bits(0x0F, 8, "E", 2)
    bad = list(frame_bits(0x0F, 8, "E", 2))
    bad[9] ^= 1  # flip the parity bit
    m.usart1.send_bits(good, 200)
    m.usart1.send_bits(tuple(bad), 200)
    m.run_for(2 * 12 * 200)
    assert not m.UCSR1A & (1 << io.UPE1)
    assert m.UDR1 == 0x0F
    assert m.UCSR1A & (1 << io.UPE1)
    assert m.UDR1 == 0x0F


def test_missing_stop_bit_and_wrong_baud_give_framing_error():
    m = Mcu()
    _sbus_usart1(m)
    no_stop = list(frame_bits(0x55, 8, "E", 2))
    no_stop[10] = 0
    m.usart1.send_bits(tuple(no_stop), 200)
    m.run_for(12 * 200)
    assert m.UCSR1A & (1 << io.FE1)
    assert m.UDR1 == 0x55
    # an 8N1 byte at 57,600 baud seen by the 100 kbaud 8E2 receiver: garbled + errors
    m.usart1.send_bits(frame_bits(0x00, 8, "N", 1), 347)
    m.run_for(20 * 347)
    assert m.UCSR1A & ((1 << io.FE1) | (1 << io.UPE1))


def test_unsupported_usart_modes_are_refused_clearly():
    m = Mcu()
    with pytest.raises(UnsupportedMode, match="synchronous"):
        m.UCSR0C = 1 << 6
    with pytest.raises(UnsupportedMode, match="9-bit"):
        m.UCSR0B = (1 << io.UCSZ2) | (1 << io.TXEN0)
