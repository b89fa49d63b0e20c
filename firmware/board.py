"""The FlightCtrl v2.1 board as the firmware sees it: which signal is on which pin or channel.

Information: the board is the emulator's (``emulator/devices/board.py``); this file
mirrors the part the firmware needs, as a C project mirrors the schematic in
a ``board.h``. ``tests/test_register_map.py`` checks the two are equal.

Pins are given as ``(port letter, bit)``; ADC inputs by their channel number
(``ADMUX`` MUX bits, single-ended).
"""

from __future__ import annotations

# ADC channels (single ended, 3.0 V external reference on AREF, 10 bit)
ADC_GYRO_YAW = 0
ADC_GYRO_ROLL = 1
ADC_GYRO_PITCH = 2
ADC_PRESSURE = 3
"""MPX4115 behind the x30.12 op-amp with PWM bias."""
ADC_BATTERY = 4
"""Battery voltage through the board's divider."""
ADC_ACC_Z = 5
ADC_ACC_Y = 6
"""Accelerometer y axis (roll)."""
ADC_ACC_X = 7
"""Accelerometer x axis (pitch)."""
N_ADC_CHANNELS = 8
ADC_FULL_SCALE = 1023
"""Largest 10-bit conversion result."""
ADC_VREF_MV = 3000
"""ADC reference voltage, mV (AREF)."""

# Digital pins
PIN_LED_GREEN = ("B", 1)
PIN_LED_RED = ("B", 0)
PIN_BUZZER = ("C", 7)
PIN_PPM = ("D", 6)
"""ICP1, PPM sum signal from the receiver."""
PIN_BIAS_COARSE = ("B", 3)
"""OC0A: PWM, RC-filtered, coarse pressure-amplifier bias."""
PIN_BIAS_FINE = ("B", 4)
"""OC0B: PWM, RC-filtered, fine pressure-amplifier bias."""
PIN_RXD0 = ("D", 0)
PIN_TXD0 = ("D", 1)
PIN_RXD1 = ("D", 2)
PIN_TXD1 = ("D", 3)

# TWI motor controllers
N_MOTORS = 6
BLCTRL_BASE_ADDRESS = 0x52
"""TWI write address (8-bit form, R/W bit clear) of motor 0; motor i is 0x52 + 2 * i."""


def blctrl_write_address(motor: int) -> int:
    """8-bit TWI write address (SLA+W) of BL-Ctrl ``motor`` (0..5)."""
    return BLCTRL_BASE_ADDRESS + 2 * motor


BATTERY_DIVIDER = 11
"""Battery volts per ADC4 volt (100 k / 10 k divider): ``plant.params`` ``1 / battery_divider_ratio``."""
PWM_BIAS_FULL_SCALE_MV = 5000
"""Pressure-bias PWM outputs swing 0..VCC = 5 V before their RC filters."""
