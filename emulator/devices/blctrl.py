"""MikroKopter BL-Ctrl brushless motor controller as a TWI slave.

Information
-----------
Motor ``i`` (0..5) answers at write address ``0x52 + 2 * i`` (8-bit form; 7-bit address
``0x29 + i``). A write transfer carries one setpoint byte (0..255, the commanded motor
power). It may be followed by a parameter block: the marker 0xC5, current limit (A),
temperature limit (deg C), maximum setpoint, bit configuration and a checksum (sum of the
four parameter bytes & 0xFF); a valid block is applied (the maximum setpoint becomes a
limit) and every byte ACKed, a wrong checksum is NACKed and nothing applied. Other extra
bytes are acknowledged and ignored. A read transfer
returns three bytes: the motor current in units of 0.1 A, the maximum command the
controller currently allows (255 = no limit; lower when it limits for current or
temperature) and the temperature in degrees C, each clipped to 0..255; further bytes
read 0xFF.

The setpoint is what the plant's motor sees (``setpoint``, or the ``on_setpoint`` wire at
the instant the byte is acknowledged; tracing observes it through
``setpoint_observers``). Current and temperature come from the plant through the
``telemetry(motor, cycle) -> (amps, celsius)`` wire (unwired: 0 A, 25 deg C).

Reversible controller (NOT THE HARDWARE: MK BL-Ctrls cannot reverse; the plant
configuration "reversible rotor" of docs/plant.md): with ``reversible = True`` a write
whose second byte is a direction marker, ``DIRECTION_FORWARD`` (0xE0) or
``DIRECTION_REVERSE`` (0xE1), sets the direction, which holds for later writes until
changed; the setpoint byte stays the magnitude 0..255. ``on_setpoint`` then receives
the signed command (-255..255): at the setpoint byte with the held direction and, when
the marker changes the direction, again at the marker byte. A controller without
``reversible`` acknowledges and ignores the markers like any other extra byte, which is
what the real hardware does.

Faults: ``present=False`` / ``answering = False`` (never answers), ``nack_from_cycle``
(stops answering, NACKing its address, from that CPU cycle on), ``max_command`` (reports
a limit). ``effective_setpoint`` is the setpoint clipped to the reported limit, which is
what the controller drives its motor with.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

BLCTRL_BASE_WRITE_ADDRESS: Final = 0x52
"""TWI write address (8-bit form) of motor 0."""
N_MOTORS: Final = 6
PARAM_MARKER: Final = 0xC5
"""Second byte of a write transfer that starts a parameter block."""
PARAM_BLOCK_BYTES: Final = 6
"""Marker, four parameters, checksum."""
DIRECTION_FORWARD: Final = 0xE0
"""Second byte of a write to a reversible controller: run forward (NOT THE HARDWARE)."""
DIRECTION_REVERSE: Final = 0xE1
"""Second byte of a write to a reversible controller: run in reverse (NOT THE HARDWARE)."""

Telemetry = Callable[[int, int], tuple[float, float]]
"""``telemetry(motor, cycle) -> (current_a, temperature_c)``."""
SetpointCallback = Callable[[int, int, int], None]
"""``on_setpoint(motor, setpoint, cycle)``: 0..255 (-255..255 from a reversible controller)."""


def _idle_telemetry(_motor: int, _cycle: int) -> tuple[float, float]:
    """An unwired controller's telemetry: no current, room temperature."""
    return 0.0, 25.0


def _clip_byte(x: float) -> int:
    v = int(x)
    return 0 if v < 0 else 255 if v > 255 else v


class BlCtrl:
    """One BL-Ctrl on the TWI bus."""

    __slots__ = (
        "motor",
        "address7",
        "present",
        "nack_from_cycle",
        "max_command",
        "telemetry",
        "on_setpoint",
        "setpoint",
        "setpoint_cycle",
        "writes",
        "reads",
        "_rx_index",
        "_tx",
        "_tx_index",
        "_block",
        "current_limit_a",
        "temperature_limit_c",
        "max_setpoint",
        "bitconfig",
        "param_writes",
        "setpoint_observers",
        "reversible",
        "reverse",
    )

    def __init__(
        self,
        motor: int,
        present: bool = True,
        nack_from_cycle: int | None = None,
        max_command: int = 255,
        telemetry: Telemetry | None = None,
        on_setpoint: SetpointCallback | None = None,
    ) -> None:
        if not 0 <= motor < N_MOTORS:
            raise ValueError(f"BL-Ctrl motor index {motor} outside 0..{N_MOTORS - 1}")
        self.motor = motor
        self.address7 = (BLCTRL_BASE_WRITE_ADDRESS + 2 * motor) >> 1
        self.present = present
        self.nack_from_cycle = nack_from_cycle
        self.max_command = max_command
        self.telemetry: Telemetry = telemetry if telemetry is not None else _idle_telemetry
        self.on_setpoint = on_setpoint
        self.setpoint = 0
        self.setpoint_cycle = -1
        self.writes = 0
        self.reads = 0
        self._rx_index = 0
        self._tx: tuple[int, int, int] = (0, 255, 0)
        self._tx_index = 0
        self._block: list[int] = []
        self.current_limit_a = 0
        self.temperature_limit_c = 0
        self.max_setpoint = 255
        self.bitconfig = 0
        self.param_writes = 0
        self.setpoint_observers: list[SetpointCallback] = []
        """Observers of setpoint writes (tracing), called after ``on_setpoint``."""
        self.reversible = False
        """Honour the direction markers (NOT THE HARDWARE; see the module docstring)."""
        self.reverse = False
        """Direction held by a reversible controller (True: the signed command is negative)."""

    @property
    def answering(self) -> bool:
        """Whether the controller is on the bus (settable: False makes it NACK from now)."""
        return self.present

    @answering.setter
    def answering(self, value: bool) -> None:
        self.present = bool(value)

    def limit(self) -> int:
        """Maximum command the controller currently allows (0..255)."""
        return min(_clip_byte(self.max_command), self.max_setpoint)

    @property
    def effective_setpoint(self) -> int:
        """The setpoint clipped to ``limit()``: what the motor is driven with."""
        return min(self.setpoint, self.limit())

    @property
    def write_address(self) -> int:
        """8-bit SLA+W address."""
        return self.address7 << 1

    def answers_at(self, cycle: int) -> bool:
        """True if the controller acknowledges its address at ``cycle``."""
        return self.present and (self.nack_from_cycle is None or cycle < self.nack_from_cycle)

    # --- TwiDevice ----------------------------------------------------------------------
    def twi_address(self, read: bool, cycle: int) -> bool:
        if not self.answers_at(cycle):
            return False
        if read:
            amps, celsius = self.telemetry(self.motor, cycle)
            self._tx = (_clip_byte(amps * 10.0), self.limit(), _clip_byte(celsius))
            self._tx_index = 0
            self.reads += 1
        else:
            self._rx_index = 0
        return True

    def twi_write(self, byte: int, cycle: int) -> bool:
        if not self.answers_at(cycle):
            return False
        i = self._rx_index
        self._rx_index = i + 1
        if i == 0:
            self.setpoint = byte
            self.setpoint_cycle = cycle
            self.writes += 1
            if self.on_setpoint is not None:
                self.on_setpoint(self.motor, -byte if self.reverse else byte, cycle)
            for fn in self.setpoint_observers:
                fn(self.motor, byte, cycle)
            return True
        if i == 1 and self.reversible and byte in (DIRECTION_FORWARD, DIRECTION_REVERSE):
            self._block = []
            rev = byte == DIRECTION_REVERSE
            if rev != self.reverse:
                self.reverse = rev
                if self.on_setpoint is not None:
                    self.on_setpoint(self.motor, -self.setpoint if rev else self.setpoint, cycle)
            return True
        if i == 1:
            self._block = [byte] if byte == PARAM_MARKER else []
            return True
        if not self._block or len(self._block) >= PARAM_BLOCK_BYTES:
            return True
        self._block.append(byte)
        if len(self._block) < PARAM_BLOCK_BYTES:
            return True
        _marker, cur, temp, mx, bits, chk = self._block
        if (cur + temp + mx + bits) & 0xFF != chk:
            return False
        self.current_limit_a, self.temperature_limit_c = cur, temp
        self.max_setpoint, self.bitconfig = mx, bits
        self.param_writes += 1
        return True

    def twi_read(self, master_ack: bool, cycle: int) -> int:
        i = self._tx_index
        self._tx_index = i + 1
        return self._tx[i] if i < 3 else 0xFF

    def twi_stop(self, cycle: int) -> None:
        self._rx_index = 0
        self._tx_index = 0
