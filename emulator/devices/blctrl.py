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

Parameter read-back (thesis 5.2.3: "get and set each of the motor controller
parameters"): a write whose second byte is ``PARAM_READ_MARKER`` (0xC6) makes the next
read transfer return the parameters the controller holds instead of its telemetry:
current limit (A), temperature limit (deg C), maximum setpoint, bit configuration and
their checksum (sum & 0xFF), ``PARAM_READ_BYTES`` bytes, then 0xFF. The request lasts
for that one read. (The real BL-Ctrl V2 reads its configuration back through its own
command set over TWI; this model keeps one marker byte beside the write block's
``PARAM_MARKER`` and the same four parameters, so the layout is Hexamac's: docs/firmware.md
"BL-Ctrl parameters".)

What the motor sees (``command``; the ``on_setpoint`` wire, tracing through
``setpoint_observers``): the setpoint byte received (``setpoint``) clipped to the limit the
controller reports (``limit()``: the fault ``max_command`` and the parameter block's maximum
setpoint), and 0 once its commands have stopped arriving for ``COMMAND_TIMEOUT_CYCLES``
(512 ms). The wire is driven with the new command at every setpoint byte (the instant it is
acknowledged), and with 0 at the instant of the timeout if the motor was running. Current
and temperature come from the plant through the ``telemetry(motor, cycle) -> (amps,
celsius)`` wire (unwired: 0 A, 25 deg C).

The limited setpoint, not the raw byte, is the hardware's behaviour: the BL-Ctrl firmware
computes its PWM from the received setpoint and then bounds it by its own limits (the V1
source published by MikroKopter clips the PWM to ``MaxPWM``, which its current limiter
lowers; the V2 firmware multiplies the setpoint by its parameter scaling, temperature
derating and current-limit factors before it writes the PWM), so the motor never sees a
command above what the controller allows, and telemetry byte 1 reports that bound.
The model clips (``min(setpoint, limit())``) as V1 does; V2 scales the setpoint by
``limit / 256`` instead, which this model does not reproduce. A changed limit reaches the
motor with the next setpoint byte (at most one 7.8 ms FlightCtrl frame later); a
parameter block that changes it hands the motor the new command at once.

Command timeout (``COMMAND_TIMEOUT_CYCLES``): a BL-Ctrl whose TWI commands stop arriving
(the FlightCtrl stops writing, the bus hangs, the wire breaks: ``answering = False``)
stops its motor after 512 ms and runs it again at the next setpoint byte. Until its first
command after power-on it is timed out (motor 0). The check runs in emulated time as one
event of the chip's scheduler (``schedule``, wired by the board) per timeout period, not
per byte; a controller without ``schedule`` (a bare device in a test) never times out by
itself but ``command_at(cycle)`` still gives what its motor would see.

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
(stops answering, NACKing its address, from that CPU cycle on; its motor then stops after
the command timeout), ``max_command`` (reports and enforces a limit).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from emulator.chip.iom1284p import F_CPU

BLCTRL_BASE_WRITE_ADDRESS: Final = 0x52
"""TWI write address (8-bit form) of motor 0."""
N_MOTORS: Final = 6
PARAM_MARKER: Final = 0xC5
"""Second byte of a write transfer that starts a parameter block."""
PARAM_BLOCK_BYTES: Final = 6
"""Marker, four parameters, checksum."""
PARAM_READ_MARKER: Final = 0xC6
"""Second byte of a write transfer that asks the next read for the parameters."""
PARAM_READ_BYTES: Final = 5
"""A parameter read: four parameters and their checksum."""
DIRECTION_FORWARD: Final = 0xE0
"""Second byte of a write to a reversible controller: run forward (NOT THE HARDWARE)."""
DIRECTION_REVERSE: Final = 0xE1
"""Second byte of a write to a reversible controller: run in reverse (NOT THE HARDWARE)."""

BLCTRL_TIMEOUT_TICKS: Final = 500
"""The BL-Ctrl firmware's command-timeout counter: reloaded with 500 at every byte it
receives in a write to its address (its TWI slave handler), counted down by one at every
tick of its millisecond clock, the command invalid (setpoint 0, motor stopped) at 0.
Source: MikroKopter's published BL-Ctrl V1 firmware (``I2C_Timeout``) and a public
reconstruction of the V2 firmware 0.31 (github.com/Janesak1977/BLCtrl20, ``twislave.c``
and ``timer.c``), which agree on the value."""
BLCTRL_TICK_NS: Final = 1_024_000
"""One tick of that clock in ns: the controller's ATmega runs at 8 MHz, its 8-bit Timer0 at
clock / 8 overflows every 256 us, and the overflow handler ticks once every 4 overflows:
4 x 256 x 8 / 8 MHz = 1.024 ms (the firmware calls it a millisecond)."""
COMMAND_TIMEOUT_CYCLES: Final = BLCTRL_TIMEOUT_TICKS * BLCTRL_TICK_NS * F_CPU // 1_000_000_000
"""How long a BL-Ctrl keeps running its motor on its last command, in FlightCtrl CPU
cycles: 500 ticks x 1.024 ms = 512 ms = 10,240,000 cycles at 20 MHz, counted from the
last byte it acknowledged in a write. (The counter's phase against the tick makes the
real timeout 511.0..512 ms; the model takes the upper end.) The FlightCtrl writes every
BL-Ctrl once per 128 Hz frame (7.8125 ms; a parameter round, only with the motors off,
skips one frame), so a working bus stays 65 frames inside the timeout."""

Telemetry = Callable[[int, int], tuple[float, float]]
"""``telemetry(motor, cycle) -> (current_a, temperature_c)``."""
SetpointCallback = Callable[[int, int, int], None]
"""``on_setpoint(motor, command, cycle)``: what the motor is driven with, 0..255 (-255..255
from a reversible controller)."""
Scheduler = Callable[[int, Callable[[int], None]], int]
"""``schedule(cycle, callback) -> seq``: the chip's event scheduler (``Core.schedule``)."""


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
        "param_reads",
        "_param_read",
        "setpoint_observers",
        "reversible",
        "reverse",
        "command",
        "last_command_cycle",
        "timeouts",
        "schedule",
        "_watch_pending",
        "_watch_due",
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
        self._tx: tuple[int, ...] = (0, 255, 0)
        self._tx_index = 0
        self._block: list[int] = []
        self.current_limit_a = 0
        self.temperature_limit_c = 0
        self.max_setpoint = 255
        self.bitconfig = 0
        self.param_writes = 0
        self.param_reads = 0
        """Read transfers that returned the parameters (``PARAM_READ_MARKER``)."""
        self._param_read = False
        self.setpoint_observers: list[SetpointCallback] = []
        """Observers of setpoint writes (tracing), called after ``on_setpoint``."""
        self.reversible = False
        """Honour the direction markers (NOT THE HARDWARE; see the module docstring)."""
        self.reverse = False
        """Direction held by a reversible controller (True: the signed command is negative)."""
        self.command = 0
        """What the motor is driven with now, 0..255 (the magnitude for a reversible
        controller): the last value handed to ``on_setpoint``."""
        self.last_command_cycle = -1
        """Cycle of the last byte acknowledged in a write (-1: none since power-on)."""
        self.timeouts = 0
        """Times the command timeout stopped a running motor."""
        self.schedule: Scheduler | None = None
        """The chip's scheduler (wired by the board): runs the command-timeout check."""
        self._watch_pending = False
        self._watch_due = 0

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
        """The setpoint received clipped to ``limit()``: what the motor is driven with while
        commands arrive."""
        return min(self.setpoint, self.limit())

    def command_at(self, cycle: int) -> int:
        """What the motor is driven with at ``cycle`` (>= the last command): the effective
        setpoint, or 0 when no command has arrived in the last ``COMMAND_TIMEOUT_CYCLES``."""
        last = self.last_command_cycle
        if last < 0 or cycle - last >= COMMAND_TIMEOUT_CYCLES:
            return 0
        return self.effective_setpoint

    def _drive(self, cycle: int) -> None:
        """Hand the motor the effective setpoint (the wire and the observers)."""
        cmd = min(self.setpoint, self.limit())
        self.command = cmd
        if self.on_setpoint is not None:
            self.on_setpoint(self.motor, -cmd if self.reverse else cmd, cycle)
        for fn in self.setpoint_observers:
            fn(self.motor, cmd, cycle)

    def _received(self, cycle: int) -> None:
        """A byte of a write arrived: the timeout restarts (one pending check at a time)."""
        self.last_command_cycle = cycle
        sched = self.schedule
        if not self._watch_pending and sched is not None:
            self._watch_pending = True
            due = cycle + COMMAND_TIMEOUT_CYCLES
            self._watch_due = due
            sched(due, self._watch)

    def _watch(self, _seq: int) -> None:
        """The timeout check, at ``_watch_due``: stop the motor, or look again later."""
        due = self.last_command_cycle + COMMAND_TIMEOUT_CYCLES
        sched = self.schedule
        if due > self._watch_due and sched is not None:  # a command came since
            self._watch_due = due
            sched(due, self._watch)
            return
        self._watch_pending = False
        if self.command == 0:
            return  # a stopped motor stays stopped: nothing to hand on
        self.command = 0
        self.timeouts += 1
        at = self._watch_due
        if self.on_setpoint is not None:
            self.on_setpoint(self.motor, 0, at)
        for fn in self.setpoint_observers:
            fn(self.motor, 0, at)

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
            if self._param_read:
                self._param_read = False
                p = (self.current_limit_a, self.temperature_limit_c, self.max_setpoint)
                b = (*p, self.bitconfig)
                self._tx = (*b, sum(b) & 0xFF)
                self.param_reads += 1
            else:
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
        self._received(cycle)
        if i == 0:
            self.setpoint = byte
            self.setpoint_cycle = cycle
            self.writes += 1
            self._drive(cycle)
            return True
        if i == 1 and self.reversible and byte in (DIRECTION_FORWARD, DIRECTION_REVERSE):
            self._block = []
            rev = byte == DIRECTION_REVERSE
            if rev != self.reverse:
                self.reverse = rev
                if self.on_setpoint is not None:
                    cmd = self.command
                    self.on_setpoint(self.motor, -cmd if rev else cmd, cycle)
            return True
        if i == 1:
            self._block = [byte] if byte == PARAM_MARKER else []
            self._param_read = byte == PARAM_READ_MARKER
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
        if min(self.setpoint, self.limit()) != self.command:
            self._drive(cycle)  # the new limit applies to the running command at once
        return True

    def twi_read(self, master_ack: bool, cycle: int) -> int:
        i = self._tx_index
        self._tx_index = i + 1
        return self._tx[i] if i < len(self._tx) else 0xFF

    def twi_stop(self, cycle: int) -> None:
        self._rx_index = 0
        self._tx_index = 0
