"""The firmware's ``avr/io.h``: the ATmega1284p register bit positions it uses.

Information: a C program names register bits through ``<avr/io.h>``; this is
the firmware's copy of exactly the names it uses, with the datasheet's bit
positions (ATmega164A/PA/324A/PA/644A/PA/1284/P datasheet, register
summary). Registers themselves are attributes of the ``mcu`` object, named as
in the datasheet. ``tests/test_register_map.py`` checks every name here
against the emulator's own table, so the two can never drift apart.

Also here: the TWI master status codes (``TWSR & 0xF8``), which ``<util/twi.h>``
provides on the real toolchain.
"""

from __future__ import annotations

from typing import Final

F_CPU: Final = 20_000_000
"""CPU clock of the FlightCtrl v2.1 crystal, Hz."""

# SREG
SREG_I: Final = 7

# MCUSR
WDRF: Final = 3
BORF: Final = 2
EXTRF: Final = 1
PORF: Final = 0

# WDTCSR
WDIF: Final = 7
WDIE: Final = 6
WDP3: Final = 5
WDCE: Final = 4
WDE: Final = 3
WDP2: Final = 2
WDP1: Final = 1
WDP0: Final = 0

# TIMER0 (pressure-bias PWM on OC0A / OC0B)
COM0A1: Final = 7
COM0A0: Final = 6
COM0B1: Final = 5
COM0B0: Final = 4
WGM01: Final = 1
WGM00: Final = 0
WGM02: Final = 3
CS02: Final = 2
CS01: Final = 1
CS00: Final = 0

# TIMER1 (PPM input capture)
ICNC1: Final = 7
ICES1: Final = 6
WGM13: Final = 4
WGM12: Final = 3
CS12: Final = 2
CS11: Final = 1
CS10: Final = 0
ICIE1: Final = 5
OCIE1B: Final = 2
OCIE1A: Final = 1
TOIE1: Final = 0
ICF1: Final = 5
OCF1B: Final = 2
OCF1A: Final = 1
TOV1: Final = 0

# TIMER2 (10 kHz tick)
WGM21: Final = 1
WGM20: Final = 0
WGM22: Final = 3
CS22: Final = 2
CS21: Final = 1
CS20: Final = 0
OCIE2B: Final = 2
OCIE2A: Final = 1
TOIE2: Final = 0
OCF2B: Final = 2
OCF2A: Final = 1
TOV2: Final = 0

# TIMER3 (128 Hz tick)
WGM33: Final = 4
WGM32: Final = 3
CS32: Final = 2
CS31: Final = 1
CS30: Final = 0
OCIE3A: Final = 1
OCF3A: Final = 1

# ADC
REFS1: Final = 7
REFS0: Final = 6
ADLAR: Final = 5
ADEN: Final = 7
ADSC: Final = 6
ADATE: Final = 5
ADIF: Final = 4
ADIE: Final = 3
ADPS2: Final = 2
ADPS1: Final = 1
ADPS0: Final = 0
ADTS2: Final = 2
ADTS1: Final = 1
ADTS0: Final = 0

# USART0 / USART1
RXC0: Final = 7
TXC0: Final = 6
UDRE0: Final = 5
FE0: Final = 4
DOR0: Final = 3
UPE0: Final = 2
U2X0: Final = 1
RXCIE0: Final = 7
TXCIE0: Final = 6
UDRIE0: Final = 5
RXEN0: Final = 4
TXEN0: Final = 3
UPM01: Final = 5
UPM00: Final = 4
USBS0: Final = 3
UCSZ01: Final = 2
UCSZ00: Final = 1
RXC1: Final = 7
TXC1: Final = 6
UDRE1: Final = 5
FE1: Final = 4
DOR1: Final = 3
UPE1: Final = 2
U2X1: Final = 1
RXCIE1: Final = 7
TXCIE1: Final = 6
UDRIE1: Final = 5
RXEN1: Final = 4
TXEN1: Final = 3
UPM11: Final = 5
UPM10: Final = 4
USBS1: Final = 3
UCSZ11: Final = 2
UCSZ10: Final = 1

# TWI
TWINT: Final = 7
TWEA: Final = 6
TWSTA: Final = 5
TWSTO: Final = 4
TWWC: Final = 3
TWEN: Final = 2
TWIE: Final = 0
TWPS1: Final = 1
TWPS0: Final = 0

# EEPROM
EEPM1: Final = 5
EEPM0: Final = 4
EERIE: Final = 3
EEMPE: Final = 2
EEPE: Final = 1
EERE: Final = 0

# TWI master status codes (TWSR & 0xF8), <util/twi.h>
TW_BUS_ERROR: Final = 0x00
TW_START: Final = 0x08
TW_REP_START: Final = 0x10
TW_MT_SLA_ACK: Final = 0x18
TW_MT_SLA_NACK: Final = 0x20
TW_MT_DATA_ACK: Final = 0x28
TW_MT_DATA_NACK: Final = 0x30
TW_MT_ARB_LOST: Final = 0x38
TW_MR_SLA_ACK: Final = 0x40
TW_MR_SLA_NACK: Final = 0x48
TW_MR_DATA_ACK: Final = 0x50
TW_MR_DATA_NACK: Final = 0x58
TW_STATUS_MASK: Final = 0xF8


def bv(bit: int) -> int:
    """``_BV(bit)``: the mask of one bit."""
    return 1 << bit
