"""ATmega1284p register bits and interrupt vectors (the emulator's ``avr/io.h``).

Bit positions and vector numbers are those of the ATmega164A/PA/324A/PA/644A/PA/1284/P
datasheet ("Reset and Interrupt Vectors" table; register descriptions). Vector numbers
follow the datasheet (RESET = 1); a lower number has higher priority.
"""

from __future__ import annotations

from typing import Final

F_CPU: Final = 20_000_000
"""CPU clock of the FlightCtrl v2.1 in Hz (20 MHz crystal)."""

# --- interrupt vectors (datasheet numbering, RESET = 1) ---------------------------------
VECTORS: Final[dict[str, int]] = {
    "RESET": 1,
    "INT0": 2,
    "INT1": 3,
    "INT2": 4,
    "PCINT0": 5,
    "PCINT1": 6,
    "PCINT2": 7,
    "PCINT3": 8,
    "WDT": 9,
    "TIMER2_COMPA": 10,
    "TIMER2_COMPB": 11,
    "TIMER2_OVF": 12,
    "TIMER1_CAPT": 13,
    "TIMER1_COMPA": 14,
    "TIMER1_COMPB": 15,
    "TIMER1_OVF": 16,
    "TIMER0_COMPA": 17,
    "TIMER0_COMPB": 18,
    "TIMER0_OVF": 19,
    "SPI_STC": 20,
    "USART0_RX": 21,
    "USART0_UDRE": 22,
    "USART0_TX": 23,
    "ANALOG_COMP": 24,
    "ADC": 25,
    "EE_READY": 26,
    "TWI": 27,
    "SPM_READY": 28,
    "USART1_RX": 29,
    "USART1_UDRE": 30,
    "USART1_TX": 31,
    "TIMER3_CAPT": 32,
    "TIMER3_COMPA": 33,
    "TIMER3_COMPB": 34,
    "TIMER3_OVF": 35,
}
VECTOR_NAMES: Final[dict[int, str]] = {v: k for k, v in VECTORS.items()}
N_VECTORS: Final = 36
"""Size of a table indexed by vector number (index 0 unused)."""

# --- SREG / MCUSR / WDTCSR --------------------------------------------------------------
SREG_I: Final = 7
JTRF: Final = 4
WDRF: Final = 3
BORF: Final = 2
EXTRF: Final = 1
PORF: Final = 0
WDIF: Final = 7
WDIE: Final = 6
WDP3: Final = 5
WDCE: Final = 4
WDE: Final = 3
WDP2: Final = 2
WDP1: Final = 1
WDP0: Final = 0

# --- timers -----------------------------------------------------------------------------
# TCCRnA
COM0A1: Final = 7
COM0A0: Final = 6
COM0B1: Final = 5
COM0B0: Final = 4
WGM01: Final = 1
WGM00: Final = 0
COM1A1: Final = 7
COM1A0: Final = 6
COM1B1: Final = 5
COM1B0: Final = 4
WGM11: Final = 1
WGM10: Final = 0
COM2A1: Final = 7
COM2A0: Final = 6
COM2B1: Final = 5
COM2B0: Final = 4
WGM21: Final = 1
WGM20: Final = 0
COM3A1: Final = 7
COM3A0: Final = 6
COM3B1: Final = 5
COM3B0: Final = 4
WGM31: Final = 1
WGM30: Final = 0
# TCCRnB
FOC0A: Final = 7
FOC0B: Final = 6
WGM02: Final = 3
CS02: Final = 2
CS01: Final = 1
CS00: Final = 0
ICNC1: Final = 7
ICES1: Final = 6
WGM13: Final = 4
WGM12: Final = 3
CS12: Final = 2
CS11: Final = 1
CS10: Final = 0
FOC2A: Final = 7
FOC2B: Final = 6
WGM22: Final = 3
CS22: Final = 2
CS21: Final = 1
CS20: Final = 0
ICNC3: Final = 7
ICES3: Final = 6
WGM33: Final = 4
WGM32: Final = 3
CS32: Final = 2
CS31: Final = 1
CS30: Final = 0
FOC1A: Final = 7
FOC1B: Final = 6
# TIMSKn / TIFRn
OCIE0B: Final = 2
OCIE0A: Final = 1
TOIE0: Final = 0
OCF0B: Final = 2
OCF0A: Final = 1
TOV0: Final = 0
ICIE1: Final = 5
OCIE1B: Final = 2
OCIE1A: Final = 1
TOIE1: Final = 0
ICF1: Final = 5
OCF1B: Final = 2
OCF1A: Final = 1
TOV1: Final = 0
OCIE2B: Final = 2
OCIE2A: Final = 1
TOIE2: Final = 0
OCF2B: Final = 2
OCF2A: Final = 1
TOV2: Final = 0
ICIE3: Final = 5
OCIE3B: Final = 2
OCIE3A: Final = 1
TOIE3: Final = 0
ICF3: Final = 5
OCF3B: Final = 2
OCF3A: Final = 1
TOV3: Final = 0

TIMER01_PRESCALERS: Final[tuple[int, ...]] = (0, 1, 8, 64, 256, 1024, 0, 0)
"""Clock-select (CSn2:0) to prescaler for TIMER0/1/3; 0 = stopped (6, 7 = external T pin)."""
TIMER2_PRESCALERS: Final[tuple[int, ...]] = (0, 1, 8, 32, 64, 128, 256, 1024)
"""Clock-select (CS22:0) to prescaler for TIMER2; 0 = stopped."""

# --- ADC --------------------------------------------------------------------------------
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
ACME: Final = 6
ADTS2: Final = 2
ADTS1: Final = 1
ADTS0: Final = 0
ADC_PRESCALERS: Final[tuple[int, ...]] = (2, 2, 4, 8, 16, 32, 64, 128)
"""ADPS2:0 to ADC clock division factor."""
ADC_CONVERSION_CLOCKS: Final = 13
"""ADC clocks per normal conversion."""
ADC_FIRST_CONVERSION_CLOCKS: Final = 25
"""ADC clocks for the first conversion after ADEN is set (analog circuitry start-up)."""
# Datasheet table "ADC Conversion Time" (sample-and-hold and conversion time, in ADC clocks
# from the start of the conversion), kept in half clocks: every prescaler is even.
ADC_NORMAL_SH_HALF_CLOCKS: Final = 3
"""Normal single-ended conversion: sample-and-hold 1.5 ADC clocks after the start."""
ADC_FIRST_SH_HALF_CLOCKS: Final = 27
"""First conversion: sample-and-hold 13.5 ADC clocks after the start."""
ADC_AUTO_SH_HALF_CLOCKS: Final = 4
"""Auto-triggered conversion: sample-and-hold 2 ADC clocks after the trigger edge."""
ADC_AUTO_CONVERSION_HALF_CLOCKS: Final = 27
"""Auto-triggered conversion: 13.5 ADC clocks from the trigger edge to the result."""

# --- USART n (same bits for 0 and 1) ----------------------------------------------------
RXC: Final = 7
TXC: Final = 6
UDRE: Final = 5
FE: Final = 4
DOR: Final = 3
UPE: Final = 2
U2X: Final = 1
MPCM: Final = 0
RXCIE: Final = 7
TXCIE: Final = 6
UDRIE: Final = 5
RXEN: Final = 4
TXEN: Final = 3
UCSZ2: Final = 2
RXB8: Final = 1
TXB8: Final = 0
UMSEL1: Final = 7
UMSEL0: Final = 6
UPM1: Final = 5
UPM0: Final = 4
USBS: Final = 3
UCSZ1: Final = 2
UCSZ0: Final = 1
UCPOL: Final = 0
# per-USART aliases the firmware may use
RXC0: Final = RXC
RXC1: Final = RXC
TXC0: Final = TXC
TXC1: Final = TXC
UDRE0: Final = UDRE
UDRE1: Final = UDRE
FE0: Final = FE
FE1: Final = FE
DOR0: Final = DOR
DOR1: Final = DOR
UPE0: Final = UPE
UPE1: Final = UPE
U2X0: Final = U2X
U2X1: Final = U2X
RXCIE0: Final = RXCIE
RXCIE1: Final = RXCIE
TXCIE0: Final = TXCIE
TXCIE1: Final = TXCIE
UDRIE0: Final = UDRIE
UDRIE1: Final = UDRIE
RXEN0: Final = RXEN
RXEN1: Final = RXEN
TXEN0: Final = TXEN
TXEN1: Final = TXEN
UCSZ02: Final = UCSZ2
UCSZ12: Final = UCSZ2
UPM01: Final = UPM1
UPM11: Final = UPM1
UPM00: Final = UPM0
UPM10: Final = UPM0
USBS0: Final = USBS
USBS1: Final = USBS
UCSZ01: Final = UCSZ1
UCSZ11: Final = UCSZ1
UCSZ00: Final = UCSZ0
UCSZ10: Final = UCSZ0

# --- TWI --------------------------------------------------------------------------------
TWINT: Final = 7
TWEA: Final = 6
TWSTA: Final = 5
TWSTO: Final = 4
TWWC: Final = 3
TWEN: Final = 2
TWIE: Final = 0
TWPS1: Final = 1
TWPS0: Final = 0
# master status codes (TWSR & 0xF8)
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
TW_NO_INFO: Final = 0xF8
TW_STATUS_MASK: Final = 0xF8
"""TWSR bits holding the status code (the rest are TWPS1:0)."""
TW_BUS_ERROR: Final = 0x00

# --- EEPROM -----------------------------------------------------------------------------
EEPM1: Final = 5
EEPM0: Final = 4
EERIE: Final = 3
EEMPE: Final = 2
EEPE: Final = 1
EERE: Final = 0
EEPROM_SIZE: Final = 4096
"""ATmega1284p EEPROM size in bytes."""
EEPROM_WRITE_CYCLES: Final = 68_000
"""Erase+write time, 3.4 ms (datasheet typical), in CPU cycles at F_CPU."""

# --- interrupt timing (datasheet "Interrupt Response Time") ----------------------------
INT_RESPONSE_CYCLES: Final = 5
"""Cycles from interrupt acceptance to the vector (PC pushed, 3-byte PC devices: 5)."""
VECTOR_JMP_CYCLES: Final = 3
"""The JMP in the vector table to the handler."""
RETI_CYCLES: Final = 5
"""RETI: PC popped, I set."""
SLEEP_WAKE_EXTRA_CYCLES: Final = 5
"""Extra response time when the interrupt wakes the CPU from (idle) sleep."""
MIN_MAIN_CYCLES_AFTER_RETI: Final = 1
"""The AVR always executes one more main-program instruction after RETI (1 cycle minimum)."""
