"""The rig: the composition root that wires plant + FlightCtrl board + firmware (+ bridges).

Information: this is the one place (with the ``fcemu`` commands that use it)
that imports ``firmware`` and ``plant``. It builds

* the ATmega1284p (``emulator.chip.mcu.Mcu``) with its EEPROM image file;
* the board (``emulator.devices.board.FlightCtrlBoard``): ADC channel ``k`` fed by
  the plant's sensor ``k`` (``plant.sensors`` numbers its analog outputs by the
  ADC pin they are wired to) at each conversion's sample instant, the filtered
  pressure-bias PWM outputs fed back to the plant, six BL-Ctrl devices on the
  TWI whose setpoints drive the plant's motors and whose telemetry is the
  plant's currents and temperatures;
* the R/C receiver of the board (S.Bus on USART1 or PPM on ICP1, chosen by
  ``rc_receiver``), driven by the pilot's sticks (``set_rc_channels``, stick
  units) and switched off by ``set_rc_signal(False)`` (R/C loss);
* the plant (``plant.Hexacopter``), resting on the ground, stepped at its own
  rate on the emulator's scheduler (integer cycle instants, no drift);
* the firmware, booted through ``mcu.boot`` (and rebooted by the chip on a
  watchdog reset).

Serial: ``rig.usart0_write(data)`` puts bytes on the FlightCtrl's RX line;
``rig.on_usart0_tx(fn)`` is called with each byte the FlightCtrl sends, at
the cycle its stop bit ends. ``fcemu run`` attaches the emulator's pty or TCP
bridge (``emulator.host.bridges``) to ``rig.mcu.usart0`` and paces with
``emulator.host.bridges.run_paced``.

Time: emulated seconds since power-on are ``mcu.cycles / F_CPU``; the plant's
time base is the same (its step k happens at cycle ``k * F_CPU / rate``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final

from emulator.chip import iom1284p as io
from emulator.chip.mcu import Mcu
from emulator.devices.board import FlightCtrlBoard
from firmware import main as fw_main
from plant.hexacopter import Hexacopter
from plant.params import HEXA_XL, HexacopterParams

F_CPU: Final = io.F_CPU
N_CHANNELS = 16
RC_US_CENTRE = 1500
"""Pulse width of a centred stick, us (full deflection +-500 us)."""
RECEIVERS = ("sbus", "ppm")


def stick_channels_neutral() -> list[int]:
    """16 channels at rest, stick units: sticks centred, throttle (channel 2) closed, switches off."""
    ch = [0] * N_CHANNELS
    ch[2] = -1000
    for k in range(4, N_CHANNELS):
        ch[k] = -1000
    return ch


class PilotSticks:
    """The stick source of the board's receiver: settable channels and link state.

    Channels are in stick units (-1000..1000), sent as 1500 +- 500 us pulse widths.
    """

    def __init__(self) -> None:
        self.channels = stick_channels_neutral()
        self.link = True

    def channels_us(self, cycle: int) -> list[int]:
        return [RC_US_CENTRE + c // 2 for c in self.channels]

    def signal_lost(self, cycle: int) -> bool:
        return not self.link


class Rig:
    """Plant + FlightCtrl board + firmware, advanced on the emulator's cycle clock.

    Args:
        seed: seed of the plant's noise and sensor spread (same seed, same bytes).
        params: physical parameters of the plant.
        plant_rate_hz: plant integration rate (steps per emulated second).
        eeprom_path: EEPROM image file (created on the first write); None = in memory.
        eeprom_image: bytes programmed at EEPROM address 0 before power-on, as an ISP
            programmer writes a ``.eep`` (``fcemu run --params``: the settings image of
            ``firmware.eeprom.make_image``); with ``eeprom_path`` also written to the file.
        rc_receiver: "sbus" or "ppm": which receiver model transmits.
        options: firmware build options (``firmware.main.BuildOptions``).
        blctrl_present: which of the six BL-Ctrls are connected.
        log_sink: ``fn(cycle, message)`` for every emulator log line as it happens.
        sensor_noise: False zeroes the sensors' white noise (offsets and drift stay).
        strict: every interrupt dispatched individually (the only mode so far; a
            bit-identical fast mode does not exist yet, so ``strict=False`` is refused).
    """

    def __init__(
        self,
        seed: int = 0,
        params: HexacopterParams = HEXA_XL,
        plant_rate_hz: int = 1000,
        eeprom_path: str | Path | None = None,
        rc_receiver: str = "sbus",
        options: fw_main.BuildOptions | None = None,
        blctrl_present: tuple[bool, ...] = (True,) * 6,
        log_sink: Callable[[int, str], None] | None = None,
        sensor_noise: bool = True,
        strict: bool = True,
        eeprom_image: bytes | None = None,
    ) -> None:
        if not strict:
            raise ValueError("only strict mode exists (no bit-identical fast mode yet)")
        if rc_receiver not in RECEIVERS:
            raise ValueError(f"rc_receiver must be one of {RECEIVERS}, not {rc_receiver!r}")
        if F_CPU % plant_rate_hz:
            raise ValueError(f"plant_rate_hz must divide {F_CPU} (got {plant_rate_hz})")
        self.seed = seed
        self.strict = True
        """Every interrupt dispatched individually (the only mode)."""
        if not sensor_noise:
            params = dataclasses.replace(
                params,
                gyro_noise_deg_s_rms=0.0,
                accel_noise_g_rms=0.0,
                pressure_sensor_noise_v_rms=0.0,
            )
        self.mcu = Mcu(eeprom_path=eeprom_path)
        if eeprom_image is not None:
            ee = self.mcu.eeprom
            ee.data[: len(eeprom_image)] = eeprom_image
            ee.persist()
        if log_sink is not None:
            self.mcu.log_observers.append(log_sink)
        self.plant = Hexacopter(params, seed=seed, rate_hz=float(plant_rate_hz))
        self.plant_step_cycles = F_CPU // plant_rate_hz
        self._plant_k = 0
        self.fw: Any = None
        self.options = options
        self.on_law_step: Callable[..., None] | None = None
        """``fn(cycle, inputs, state, outputs, state_next)`` after every law step."""
        m = self.mcu
        sensors = self.plant.sensors
        self.sticks = PilotSticks()
        self.rc_receiver = rc_receiver
        self.board = FlightCtrlBoard(
            m, sticks=self.sticks, rc=rc_receiver, motors_present=tuple(blctrl_present)
        )

        def volts(ch: int, cycle: int) -> float:
            # ADC channel ch is the plant's sensor ch; called on the typed sensors (not
            # through a bound-method object) so that the compiled call is direct
            return sensors.volts(ch, cycle / F_CPU)

        self.board.adc_source = volts
        self.board.on_bias_volts = self._on_bias
        self.setpoints = [0] * 6
        self.blctrl = self.board.motors
        for b in self.blctrl:
            b.telemetry = self._telemetry
            b.on_setpoint = self._on_setpoint
        if params.reversible_rotor:  # NOT THE HARDWARE (docs/plant.md): a signed command
            self.blctrl[params.reversible_rotor - 1].reversible = True
        # plant steps
        m.schedule(self.plant_step_cycles, self._plant_step)
        # firmware
        m.boot(self._entry)

    # --- wiring ---------------------------------------------------------------------
    def _entry(self, mcu: Mcu) -> None:
        self.fw = fw_main.entry(mcu, self.options)
        self.fw.law_hook = self._law_hook

    def _law_hook(self, *args: Any) -> None:
        if self.on_law_step is not None:
            self.on_law_step(self.mcu.cycles, *args)

    def _telemetry(self, motor: int, _cycle: int) -> tuple[float, float]:
        return self.plant.motor_current_a(motor), self.plant.motor_temperature_c(motor)

    def _on_setpoint(self, motor: int, setpoint: int, _cycle: int) -> None:
        self.setpoints[motor] = setpoint
        self.plant.set_motor_setpoints(self.setpoints)

    def _on_bias(self, coarse_v: float, fine_v: float, _cycle: int) -> None:
        self.plant.set_pressure_bias(coarse_v, fine_v)

    def _plant_step(self, _seq: int) -> None:
        m = self.mcu
        self.plant.step()
        self._plant_k += 1
        m.schedule((self._plant_k + 1) * self.plant_step_cycles, self._plant_step)

    # --- control -------------------------------------------------------------------
    @property
    def cycles(self) -> int:
        return self.mcu.cycles

    @property
    def time_s(self) -> float:
        """Emulated seconds since power-on."""
        return self.mcu.cycles / F_CPU

    def run_until(self, t_s: float) -> None:
        """Advance emulated time to ``t_s`` seconds since power-on."""
        self.mcu.run_until(round(t_s * F_CPU))

    def run_for(self, seconds: float) -> None:
        self.mcu.run_for(round(seconds * F_CPU))

    def set_rc_channels(self, channels: list[int]) -> None:
        """The pilot's 16 channels, stick units -1000..1000 (throttle -1000 = closed)."""
        if len(channels) > N_CHANNELS:
            raise ValueError(f"at most {N_CHANNELS} R/C channels")
        ch = [max(-1000, min(1000, int(c))) for c in channels]
        ch += [-1000] * (N_CHANNELS - len(ch))
        self.sticks.channels = ch

    def set_rc_signal(self, on: bool) -> None:
        """The radio link on or off (off: S.Bus frames flagged lost, PPM line idle)."""
        self.sticks.link = on

    def usart0_write(self, data: bytes) -> None:
        """Bytes onto the FlightCtrl's USART0 RX line (back to back at its baud rate)."""
        self.mcu.usart0.host_write(bytes(data))

    def on_usart0_tx(self, fn: Callable[[int], None]) -> None:
        """Call ``fn(byte)`` for every byte the FlightCtrl transmits on USART0."""
        self.mcu.usart0.tx_observers.append(fn)

    def counters(self) -> dict[str, int | float]:
        """Firmware CPU accounting and error counters (the debug stream's, as numbers)."""
        fw = self.fw
        return {
            "loops": fw.loops,
            "overruns": fw.overruns,
            "loop_us": fw.loop_us,
            "loop_max_us": fw.loop_max_us,
            "loop_max_cycles": fw.loop_max_us * fw_main.CYCLES_PER_US,
            "isr_load_permille": fw.isr_load_permille,
            "handler_load": self.mcu.stats.handler_cycles() / max(1, self.mcu.cycles),
            "serial_errors": fw.serial.errors(),
            "twi_no_answer": fw.motors.no_answer,
            "twi_bus_errors": fw.motors.bus_errors,
        }

    def log_lines(self) -> list[tuple[float, str]]:
        """The emulator log so far as ``(seconds, message)``."""
        return [(c / F_CPU, s) for c, s in self.mcu.log_lines]
