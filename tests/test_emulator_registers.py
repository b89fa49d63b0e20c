"""Every register the MCU interface promises exists under its datasheet name, reads as an
int in range and takes a write; read-only ones refuse writes clearly."""

from __future__ import annotations

import pytest

from emulator.chip.mcu import HOT_REGISTERS, Mcu, McuError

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


def test_every_declared_register_is_an_attribute_and_every_promised_one_is_declared():
    m = Mcu()
    names = m.register_names()
    assert len(names) == len(set(names))
    for name in names:  # a property (a getset descriptor when compiled)
        assert hasattr(getattr(type(m), name, None), "__set__"), name
    assert set(REGS_8) | set(REGS_16) | {"ADC"} <= set(names)


def test_the_hot_registers_are_few_and_all_declared_by_their_peripherals():
    assert {"OCR1B", "TIFR1", "UDR0"} <= HOT_REGISTERS
    assert len(HOT_REGISTERS) < 20
    assert set(HOT_REGISTERS) <= set(Mcu().register_names())


def _drive(m: Mcu, name: str, via_attribute: bool) -> list[int]:
    """Write a few values to register ``name`` of a running chip and read it back, either
    through the attribute or through the register file; the reads, and the cycle count
    when it is done, are what must agree."""
    m.TCCR1B = 1  # TIMER1 and TIMER3 running: TCNT / TIFR / OCR writes mean something
    m.TCCR3B = 2
    m.TWCR = 1 << 2  # TWEN
    m.UCSR0B = m.UCSR1B = 0x18  # RXEN | TXEN
    out: list[int] = []
    for v in (0, 0x5A, 0x42):  # (bit 0 clear: MPCM in UCSRnA is not modelled)
        if name != "ADC":
            if via_attribute:
                setattr(m, name, v)
            else:
                m.write_register(name, v)
        m.run_for(37)
        out.append(getattr(m, name) if via_attribute else m.read_register(name))
    out.append(m.cycles)
    return out


@pytest.mark.parametrize("name", sorted(HOT_REGISTERS))
def test_a_hot_register_property_does_what_its_declared_read_and_write_do(name):
    assert _drive(Mcu(), name, True) == _drive(Mcu(), name, False)
