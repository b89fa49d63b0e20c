"""Every register the MCU interface promises exists under its datasheet name, reads as an
int in range and takes a write; read-only ones refuse writes clearly."""

from __future__ import annotations

import pytest

from emulator.chip.mcu import Mcu, McuError

REGS_8 = [
    "SREG",
    "MCUSR",
    "WDTCSR",
    "DDRA",
    "DDRB",
    "DDRC",
    "DDRD",
    "PORTA",
    "PORTB",
    "PORTC",
    "PORTD",
    "PINA",
    "PINB",
    "PINC",
    "PIND",
    "TCCR0A",
    "TCCR0B",
    "TCNT0",
    "OCR0A",
    "OCR0B",
    "TIMSK0",
    "TIFR0",
    "TCCR1A",
    "TCCR1B",
    "TCCR1C",
    "TIMSK1",
    "TIFR1",
    "TCCR2A",
    "TCCR2B",
    "TCNT2",
    "OCR2A",
    "OCR2B",
    "TIMSK2",
    "TIFR2",
    "TCCR3A",
    "TCCR3B",
    "TIMSK3",
    "TIFR3",
    "ADMUX",
    "ADCSRA",
    "ADCSRB",
    "DIDR0",
    "UCSR0A",
    "UCSR0B",
    "UCSR0C",
    "UDR0",
    "UCSR1A",
    "UCSR1B",
    "UCSR1C",
    "UDR1",
    "TWBR",
    "TWSR",
    "TWAR",
    "TWDR",
    "TWCR",
    "EEDR",
    "EECR",
]
REGS_16 = [
    "TCNT1",
    "OCR1A",
    "OCR1B",
    "ICR1",
    "TCNT3",
    "OCR3A",
    "OCR3B",
    "ICR3",
    "UBRR0",
    "UBRR1",
    "EEAR",
]


@pytest.mark.parametrize("name", REGS_8)
def test_8bit_register_reads_in_range_and_accepts_a_write(name):
    m = Mcu()
    v = getattr(m, name)
    assert isinstance(v, int) and 0 <= v <= 0xFF
    setattr(m, name, 0)
    assert 0 <= getattr(m, name) <= 0xFF


@pytest.mark.parametrize("name", REGS_16)
def test_16bit_register_pair_reads_and_writes_as_one_value(name):
    m = Mcu()
    setattr(m, name, 0x0123)
    assert getattr(m, name) == 0x0123


def test_adc_result_is_read_only():
    m = Mcu()
    assert m.ADC == 0
    with pytest.raises(McuError, match="read-only"):
        m.ADC = 5
