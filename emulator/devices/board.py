"""The MikroKopter FlightCtrl v2.1 board around the ATmega1284p.

Information
-----------
This module is the board's single source of truth for wiring (``firmware/board.py``
mirrors it for the firmware; ``tests/test_register_map.py`` checks they agree):

=====================================  =========================================
gyro yaw, roll, pitch (ADXRS620)       ADC0, ADC1, ADC2
pressure, amplified (MPX4115, x30.12)  ADC3
battery divider                        ADC4
accel z, y (roll), x (pitch)           ADC5, ADC6, ADC7
pressure bias coarse / fine (PWM, RC)  OC0A (PB3), OC0B (PB4)
LED green / red                        PB1 / PB0
buzzer                                 PC7
PPM receiver                           ICP1 (PD6)
S.Bus receiver (inverted by the board) RXD1 (USART1)
ground station / vision computer       USART0
six BL-Ctrl motor controllers          TWI, write address 0x52 + 2 * i
=====================================  =========================================

Wires to the rig (the plant; docs/emulator.md, "Hooks"): ``adc_source`` (volts of each
ADC channel at a cycle), ``on_bias_volts`` (the RC-filtered pressure-bias PWM outputs
changed), ``motors[i]`` (BL-Ctrl setpoint, ``on_setpoint``, ``telemetry``),
``on_indicator`` (LEDs, buzzer). The PWM bias outputs are given as their filtered DC value
``duty * VCC`` (steady state of the board's RC filter; its time constant is not
modelled). LEDs and buzzer are taken as active high (pin high = on).
"""

from __future__ import annotations

from collections.abc import Callable

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu
from emulator.devices.blctrl import BLCTRL_BASE_WRITE_ADDRESS, BlCtrl
from emulator.devices.rc import PpmReceiver, SbusReceiver, StickSource

# --- ADC channels (single ended) ----------------------------------------------------------
ADC_GYRO_YAW = 0
ADC_GYRO_ROLL = 1
ADC_GYRO_PITCH = 2
ADC_PRESSURE = 3
ADC_BATTERY = 4
ADC_ACC_Z = 5
ADC_ACC_Y = 6
ADC_ACC_X = 7
N_ADC_CHANNELS = 8
ADC_FULL_SCALE = 1023
ADC_VREF_MV = 3000
"""External reference on AREF, mV."""
ADC_VREF_V = ADC_VREF_MV / 1000.0
VCC_V = 5.0
"""Board logic supply (AVCC, PWM high level), volts."""

# --- pins -----------------------------------------------------------------------------------
PIN_LED_GREEN = ("B", 1)
PIN_LED_RED = ("B", 0)
PIN_BUZZER = ("C", 7)
PIN_PPM = ("D", 6)
PIN_BIAS_COARSE = ("B", 3)
PIN_BIAS_FINE = ("B", 4)
PIN_RXD0 = ("D", 0)
PIN_TXD0 = ("D", 1)
PIN_RXD1 = ("D", 2)
PIN_TXD1 = ("D", 3)

# --- TWI --------------------------------------------------------------------------------------
N_MOTORS = 6
BLCTRL_BASE_ADDRESS = BLCTRL_BASE_WRITE_ADDRESS


def blctrl_write_address(motor: int) -> int:
    """8-bit TWI write address (SLA+W) of BL-Ctrl ``motor`` (0..5)."""
    return BLCTRL_BASE_ADDRESS + 2 * motor


AdcSource = Callable[[int, int], float]
"""``volts(channel, cycle)`` for ADC channels 0..7."""
BiasCallback = Callable[[float, float, int], None]
"""``on_bias_volts(coarse_v, fine_v, cycle)``."""
IndicatorCallback = Callable[[str, bool, int], None]
"""``on_indicator(name, on, cycle)``; names "led_green", "led_red", "buzzer"."""


def _idle_volts(_channel: int, _cycle: int) -> float:
    return 0.0


_INVERTED: dict[tuple[int, ...], tuple[int, ...]] = {}
"""Memo of the S.Bus inverter: wire levels -> RXD1 levels."""
_INVERTED_MAX = 4096
"""Bound on the memo (corrupted frames are rare; the table never grows without limit)."""


class FlightCtrlBoard:
    """The board: wires an ``Mcu`` to its sensors' ADC inputs, indicators, R/C receiver
    and BL-Ctrls.

    ``rc``: ``"sbus"``, ``"ppm"`` or ``None`` (no receiver); ``sticks`` drives it.
    ``motors_present``: which of the six BL-Ctrls are on the bus.
    """

    def __init__(
        self,
        mcu: Mcu,
        sticks: StickSource | None = None,
        rc: str | None = "sbus",
        motors_present: tuple[bool, ...] = (True,) * N_MOTORS,
    ) -> None:
        if len(motors_present) != N_MOTORS:
            raise ValueError(f"motors_present needs {N_MOTORS} entries")
        if rc not in ("sbus", "ppm", None):
            raise ValueError(f"rc must be 'sbus', 'ppm' or None, not {rc!r}")
        self.mcu = mcu
        self.on_bias_volts: BiasCallback | None = None
        self.on_indicator: IndicatorCallback | None = None
        mcu.adc.aref_volts = ADC_VREF_V
        mcu.adc.avcc_volts = VCC_V
        mcu.adc.volts_source = _idle_volts
        self.motors = [BlCtrl(i, present=motors_present[i]) for i in range(N_MOTORS)]
        for dev in self.motors:
            mcu.twi.attach(dev)
            dev.schedule = mcu.schedule  # the BL-Ctrl's command timeout runs in emulated time
        self.led_green = False
        self.led_red = False
        self.buzzer = False
        self.bias_volts = (0.0, 0.0)
        mcu.ports["B"].output_observers.append(self._port_changed)
        mcu.ports["C"].output_observers.append(self._port_changed)
        mcu.timer0.on_config_change = self._update_bias
        self.sbus: SbusReceiver | None = None
        self.ppm: PpmReceiver | None = None
        if sticks is not None and rc == "sbus":
            self.sbus = SbusReceiver(mcu, sticks, self._sbus_wire)
        elif sticks is not None and rc == "ppm":
            self.ppm = PpmReceiver(mcu, sticks, self._ppm_pin)

    # --- ADC --------------------------------------------------------------------------------
    @property
    def adc_source(self) -> AdcSource:
        """``volts(channel, cycle)``: the analog input of each ADC channel (the rig sets
        this to the plant's sensor model). Called at each conversion start."""
        return self.mcu.adc.volts_source

    @adc_source.setter
    def adc_source(self, fn: AdcSource) -> None:
        if not callable(fn):
            raise TypeError("adc_source must be callable as volts(channel, cycle)")
        self.mcu.adc.volts_source = fn

    # --- R/C ----------------------------------------------------------------------------------
    def _sbus_wire(self, wire_levels: tuple[int, ...], bit_cycles: int) -> None:
        # the board's inverter between the receiver and RXD1 (memoised: a pure function of
        # the levels, and a receiver sends at most 256 distinct frames per format)
        inv = _INVERTED.get(wire_levels)
        if inv is None:
            inv = tuple(1 - x for x in wire_levels)
            if len(_INVERTED) < _INVERTED_MAX:
                _INVERTED[wire_levels] = inv
        self.mcu.usart1.send_bits(inv, bit_cycles)

    def _ppm_pin(self, level: int) -> None:
        letter, bit = PIN_PPM
        self.mcu.ports[letter].drive(bit, level)
        self.mcu.timer1.set_icp(level)

    # --- motors -------------------------------------------------------------------------------
    def setpoints(self) -> list[int]:
        """The six BL-Ctrl setpoints (0..255) last written by the firmware (raw bytes; what
        each motor is driven with is ``motors[i].command``: limited, 0 after a timeout)."""
        return [d.setpoint for d in self.motors]

    # --- outputs ------------------------------------------------------------------------------
    def _port_changed(self, letter: str, out: int) -> None:
        cyc = self.mcu.cycles
        cb = self.on_indicator
        for name, (pl, bit) in (
            ("led_green", PIN_LED_GREEN),
            ("led_red", PIN_LED_RED),
            ("buzzer", PIN_BUZZER),
        ):
            if pl != letter:
                continue
            on = bool(out >> bit & 1)
            if on != getattr(self, name):
                setattr(self, name, on)
                if cb is not None:
                    cb(name, on, cyc)
        if letter == "B":
            self._update_bias()

    def _pin_volts(self, pin: tuple[str, int], channel: str) -> float:
        letter, bit = pin
        port = self.mcu.ports[letter]
        if not port.ddr >> bit & 1:
            return 0.0  # input: the filter capacitor discharges through the load
        duty = self.mcu.timer0.pwm_duty(channel)
        if duty is None:
            return VCC_V if port.port >> bit & 1 else 0.0
        return duty * VCC_V

    def _update_bias(self) -> None:
        v = (self._pin_volts(PIN_BIAS_COARSE, "A"), self._pin_volts(PIN_BIAS_FINE, "B"))
        if v != self.bias_volts:
            self.bias_volts = v
            if self.on_bias_volts is not None:
                self.on_bias_volts(v[0], v[1], self.mcu.cycles)


__all__ = ["FlightCtrlBoard", "io"]
