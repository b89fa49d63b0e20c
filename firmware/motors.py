"""Motors unit: the TWI master that sends setpoints to the six BL-Ctrls and reads their telemetry.

Information (thesis 5.3.1 main 7 and 5.3.2 interrupt 6): main-loop step 7
only starts a round (``TWCR`` with ``TWSTA``); every further action happens
in the TWI handler, one status code at a time. A round visits motors 0..5:

    START, SLA+W (0x52 + 2i), setpoint, REPEATED START, SLA+R (0x53 + 2i),
    current (ACK), max setpoint (ACK), temperature (NACK), REPEATED START ...
    ... STOP after motor 5.

The bus runs at 400 kHz (``TWBR = 17``, prescaler 1: 20 MHz / (16 + 2 * 17)),
so a round takes about 1.5 ms of bus time, well inside one 7.8 ms frame.

Error paths: a BL-Ctrl that does not acknowledge its address (status 0x20 or
0x48) or a data byte (0x30) is marked as not answering for this round and the
round goes on with the next motor; lost arbitration (0x38) restarts the
current motor; a bus error (0x00) or an unexpected status releases the bus
with STOP and ends the round (counted). After each round the main program
compares who answered with who is expected (``present``, from the query of
initialisation step 6) and reports a BL-Ctrl that stopped answering, so a
failure is reported in the frame after the round that saw it.

Parameter forwarding (serial ``w``, only while the motors are off): a round
of its own for one motor, which writes setpoint 0 followed by the six-byte
block ``0xC5, current limit A, temperature limit C, max setpoint, bitconfig,
checksum`` (checksum = sum of the four parameters & 0xFF) and then reads the
telemetry back. The leading 0 keeps the transfer harmless to a BL-Ctrl that
takes only the first byte of a write (the setpoint) and ignores the rest.

Parameter read-back (serial ``u``, and after every ``w``; thesis 5.2.3 "get and set
each of the motor controller parameters"): a round of its own for one motor, which
writes setpoint 0 followed by ``PARAM_READ_MARKER`` (0xC6) and then reads
``PARAM_READ_BYTES`` bytes back instead of the telemetry: current limit A, temperature
limit C, max setpoint, bitconfig and their checksum (``params_read``,
``param_read_ok``). The BL-Ctrl side is ``emulator/devices/blctrl.py``.

Direction marker (NOT THE HARDWARE; docs/plant.md "Reversible rotor"): a setpoint
round may name one motor whose write carries a second byte, ``DIRECTION_FORWARD``
(0xE0) or ``DIRECTION_REVERSE`` (0xE1), after its setpoint (the magnitude). Only a
build with a reversible rotor sends it (``BuildOptions.reversible_rotor``, while the
adaptive law mixes that rotor signed); every other round is byte for byte as before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Final

from firmware import board, costs
from firmware.cint import wrapu8, wrapu16
from firmware.iom1284p import (
    TW_MR_DATA_ACK,
    TW_MR_DATA_NACK,
    TW_MR_SLA_ACK,
    TW_MR_SLA_NACK,
    TW_MT_ARB_LOST,
    TW_MT_DATA_ACK,
    TW_MT_DATA_NACK,
    TW_MT_SLA_ACK,
    TW_MT_SLA_NACK,
    TW_REP_START,
    TW_START,
    TW_STATUS_MASK,
    TWEA,
    TWEN,
    TWIE,
    TWINT,
    TWSTA,
    TWSTO,
    bv,
)

if TYPE_CHECKING:
    from emulator.chip.mcu import Mcu  # typing only: the chip (docs/architecture.md)
    from firmware.timing import Timing

TWBR_VALUE: Final = 17
"""SCL = 20 MHz / (16 + 2 * 17 * 1) = 400 kHz."""
TELEMETRY_BYTES: Final = 3
PARAM_MARKER: Final = 0xC5
PARAM_READ_MARKER: Final = 0xC6
"""Second byte of a write that asks the BL-Ctrl's next read for its parameters."""
PARAM_READ_BYTES: Final = 5
"""A parameter read: current limit, temperature limit, max setpoint, bitconfig, checksum."""
N_MOTORS: Final[int] = board.N_MOTORS
ALL_MOTORS_MASK: Final[int] = (1 << N_MOTORS) - 1

_GO: Final[int] = bv(TWINT) | bv(TWEN) | bv(TWIE)
_START: Final[int] = _GO | bv(TWSTA)
_STOP: Final[int] = bv(TWINT) | bv(TWEN) | bv(TWSTO)
_GO_ACK: Final[int] = _GO | bv(TWEA)
_COST_START: Final[int] = costs.COST_ISR_TWI_START
_COST_REP_START: Final[int] = costs.COST_ISR_TWI_REP_START
_COST_MT_SLA_ACK: Final[int] = costs.COST_ISR_TWI_MT_SLA_ACK
_COST_MT_DATA_ACK: Final[int] = costs.COST_ISR_TWI_MT_DATA_ACK
_COST_MT_DATA_ACK_READ: Final[int] = costs.COST_ISR_TWI_MT_DATA_ACK_READ
_COST_MT_SLA_NACK_NEXT: Final[int] = costs.COST_ISR_TWI_MT_SLA_NACK_NEXT
_COST_MT_SLA_NACK_STOP: Final[int] = costs.COST_ISR_TWI_MT_SLA_NACK_STOP
_COST_MT_DATA_NACK_NEXT: Final[int] = costs.COST_ISR_TWI_MT_DATA_NACK_NEXT
_COST_MT_DATA_NACK_STOP: Final[int] = costs.COST_ISR_TWI_MT_DATA_NACK_STOP
_COST_MR_SLA_NACK_NEXT: Final[int] = costs.COST_ISR_TWI_MR_SLA_NACK_NEXT
_COST_MR_SLA_NACK_STOP: Final[int] = costs.COST_ISR_TWI_MR_SLA_NACK_STOP
_COST_MR_SLA_ACK: Final[int] = costs.COST_ISR_TWI_MR_SLA_ACK
_COST_MR_DATA_ACK: Final[int] = costs.COST_ISR_TWI_MR_DATA_ACK
_COST_MR_DATA_NACK_NEXT: Final[int] = costs.COST_ISR_TWI_MR_DATA_NACK_NEXT
_COST_MR_DATA_NACK_STOP: Final[int] = costs.COST_ISR_TWI_MR_DATA_NACK_STOP
_COST_ARB_LOST: Final[int] = costs.COST_ISR_TWI_ARB_LOST
_COST_BUS_ERROR: Final[int] = costs.COST_ISR_TWI_BUS_ERROR
"""Module constants are ``Final`` (C statics when compiled by mypyc), the handler's measured
path costs too (one per status code; NEXT: on to the next motor, STOP: the round ends)."""

ROUND_SETPOINTS: Final = 0
ROUND_PARAMS: Final = 1
ROUND_PARAM_READ: Final = 2
DIRECTION_FORWARD: Final = 0xE0
"""Second byte of a write to a reversible BL-Ctrl: run forward (NOT THE HARDWARE)."""
DIRECTION_REVERSE: Final = 0xE1
"""Second byte of a write to a reversible BL-Ctrl: run in reverse (NOT THE HARDWARE)."""
NO_MARKER: Final = -1


def param_block(
    current_limit_a: int, temperature_limit_c: int, max_setpoint: int, bitconfig: int
) -> list[int]:
    """The bytes of a parameter write: setpoint 0, marker, four values, checksum."""
    vals = [
        current_limit_a & 0xFF,
        temperature_limit_c & 0xFF,
        max_setpoint & 0xFF,
        bitconfig & 0xFF,
    ]
    return [0, PARAM_MARKER, *vals, wrapu8(sum(vals))]


class Motors:
    """TWI master state and BL-Ctrl bookkeeping."""

    def __init__(self, mcu: Any, timing: Timing) -> None:
        self.mcu = mcu
        self.timing = timing
        self.setpoints: list[int] = [0] * N_MOTORS
        """Setpoints of the round in progress, 0..255."""
        self.marker_motor: int = NO_MARKER
        """Motor index 0..5 whose write in the round in progress carries ``marker``
        (NOT THE HARDWARE), or ``NO_MARKER``."""
        self.marker: int = DIRECTION_FORWARD
        self.next_extra: int = 0
        """Cycles the marker's code adds to each handler path that loads the next motor:
        ``costs.REVERSIBLE_TWI_NEXT_EXTRA`` in a build with a reversible rotor (NOT THE
        HARDWARE, set by the main program), else 0."""
        self.current_da: list[int] = [0] * N_MOTORS
        """Motor current reported by each BL-Ctrl, 0.1 A."""
        self.max_setpoint: list[int] = [0] * N_MOTORS
        self.temperature_c: list[int] = [0] * N_MOTORS
        self.present: int = 0
        """Bit i: BL-Ctrl i answered the query of initialisation step 6."""
        self.answered: int = 0
        """Bit i: BL-Ctrl i answered in the last completed round."""
        self.missing: int = 0
        """Bit i: an expected BL-Ctrl that did not answer the last completed round."""
        self.busy: bool = False
        self.rounds: int = 0
        """Completed rounds, uint16_t."""
        self.no_answer: int = 0
        """Address or data bytes not acknowledged, uint16_t."""
        self.bus_errors: int = 0
        """Bus errors and unexpected status codes, uint16_t."""
        self.skipped: int = 0
        """Rounds not started because the previous one was still running, uint16_t."""
        # the round in progress (handler state)
        self._kind: int = ROUND_SETPOINTS
        self._motor: int = 0
        self._last_motor: int = N_MOTORS - 1
        self._reading: bool = False
        self._tx: list[int] = []
        self._tx_pos: int = 0
        self._rx: list[int] = [0] * PARAM_READ_BYTES
        self._rx_pos: int = 0
        self._rx_len: int = TELEMETRY_BYTES
        self._round_answered: int = 0
        self._param_block: list[int] = []
        self.param_result: int = -1
        """Result of the last parameter round (write or read): -1 none yet, 0 ok, 2 not
        acknowledged."""
        self.params_read: list[int] = [0, 0, 0, 0]
        """The last parameter read: current limit A, temperature limit C, max setpoint,
        bitconfig, as the BL-Ctrl returned them."""
        self.param_read_ok: bool = False
        """The last parameter read's checksum matched."""

    def init(self) -> None:
        """Part of initialisation step 6: TWI bit rate and handler (the query is the main's)."""
        m = self.mcu
        m.set_vector("TWI", self.isr_twi)
        m.TWSR = 0
        m.TWBR = TWBR_VALUE

    # --- starting rounds (main program) -------------------------------------------
    def start_setpoints(
        self, setpoints: list[int], marker_motor: int = NO_MARKER, marker: int = DIRECTION_FORWARD
    ) -> bool:
        """Main-loop step 7: start a round sending ``setpoints`` (six 0..255); False if busy.

        ``marker_motor`` 0..5: that motor's write also carries the direction ``marker``
        (NOT THE HARDWARE, module docstring); ``NO_MARKER``: none (the hardware).
        """
        if self.busy:
            self.skipped = wrapu16(self.skipped + 1)
            return False
        self.setpoints = [s & 0xFF for s in setpoints]
        self.marker_motor = marker_motor
        self.marker = marker & 0xFF
        self._begin(ROUND_SETPOINTS, 0, N_MOTORS - 1)
        return True

    def start_params(self, motor: int, block: list[int]) -> bool:
        """Start a parameter round for one motor; False if a round is running."""
        if self.busy:
            return False
        self.param_result = -1
        self._param_block = list(block)
        self._begin(ROUND_PARAMS, motor, motor)
        return True

    def start_param_read(self, motor: int) -> bool:
        """Start a parameter read round for one motor; False if a round is running."""
        if self.busy:
            return False
        self.param_result = -1
        self.param_read_ok = False
        self._param_block = [0, PARAM_READ_MARKER]
        self._begin(ROUND_PARAM_READ, motor, motor)
        return True

    def _begin(self, kind: int, first: int, last: int) -> None:
        self._kind = kind
        self._rx_len = PARAM_READ_BYTES if kind == ROUND_PARAM_READ else TELEMETRY_BYTES
        self._motor = first
        self._last_motor = last
        self._round_answered = 0
        self._load_motor()
        self.busy = True
        self.mcu.TWCR = _START

    def _load_motor(self) -> None:
        i = self._motor
        self._reading = False
        if self._kind != ROUND_SETPOINTS:
            self._tx = self._param_block
        elif i == self.marker_motor:
            self._tx = [self.setpoints[i], self.marker]
        else:
            self._tx = [self.setpoints[i]]
        self._tx_pos = 0
        self._rx_pos = 0

    # --- the handler --------------------------------------------------------------
    def _next_motor(self) -> bool:
        """Go on with the next motor (REPEATED START, True) or end the round (STOP, False)."""
        m: Mcu = self.mcu  # typed: the register writes are native calls when compiled
        if self._motor < self._last_motor:
            self._motor += 1
            self._load_motor()
            m.TWCR = _START
            return True
        m.TWCR = _STOP
        self._finish()
        return False

    def _finish(self) -> None:
        self.busy = False
        self.rounds = wrapu16(self.rounds + 1)
        if self._kind == ROUND_SETPOINTS:
            self.answered = self._round_answered
        else:
            self.param_result = 0 if self._round_answered else 2

    def isr_twi(self) -> int:
        """TWI: one step of the master state machine, by status code."""
        m: Mcu = self.mcu  # typed: the register accesses are native calls when compiled
        twsr: int = m.TWSR  # typed: native comparisons below when compiled
        status = twsr & TW_STATUS_MASK
        i = self._motor
        if status in (TW_START, TW_REP_START):
            addr = board.blctrl_write_address(i)
            m.TWDR = addr | 1 if self._reading else addr
            m.TWCR = _GO
            cost = _COST_START if status == TW_START else _COST_REP_START
        elif status in (TW_MT_SLA_ACK, TW_MT_DATA_ACK):
            if self._tx_pos < len(self._tx):
                m.TWDR = self._tx[self._tx_pos]
                self._tx_pos += 1
                m.TWCR = _GO
                cost = _COST_MT_SLA_ACK if status == TW_MT_SLA_ACK else _COST_MT_DATA_ACK
            else:
                self._reading = True
                m.TWCR = _START
                cost = _COST_MT_DATA_ACK_READ
        elif status in (TW_MT_SLA_NACK, TW_MT_DATA_NACK, TW_MR_SLA_NACK):
            self.no_answer = wrapu16(self.no_answer + 1)
            more = self._next_motor()
            if status == TW_MT_SLA_NACK:
                cost = _COST_MT_SLA_NACK_NEXT if more else _COST_MT_SLA_NACK_STOP
            elif status == TW_MT_DATA_NACK:
                cost = _COST_MT_DATA_NACK_NEXT if more else _COST_MT_DATA_NACK_STOP
            else:
                cost = _COST_MR_SLA_NACK_NEXT if more else _COST_MR_SLA_NACK_STOP
            if more:
                cost += self.next_extra
        elif status == TW_MR_SLA_ACK:
            m.TWCR = _GO_ACK
            cost = _COST_MR_SLA_ACK
        elif status == TW_MR_DATA_ACK:
            self._rx[self._rx_pos] = m.TWDR
            self._rx_pos += 1
            m.TWCR = _GO_ACK if self._rx_pos < self._rx_len - 1 else _GO
            cost = _COST_MR_DATA_ACK
        elif status == TW_MR_DATA_NACK:
            rx = self._rx
            rx[self._rx_pos] = m.TWDR
            if self._kind == ROUND_PARAM_READ:
                self.params_read = [rx[0], rx[1], rx[2], rx[3]]
                self.param_read_ok = wrapu8(rx[0] + rx[1] + rx[2] + rx[3]) == rx[4]
            else:
                self.current_da[i] = rx[0]
                self.max_setpoint[i] = rx[1]
                self.temperature_c[i] = rx[2]
            self._round_answered |= 1 << i
            more = self._next_motor()
            cost = _COST_MR_DATA_NACK_NEXT + self.next_extra if more else _COST_MR_DATA_NACK_STOP
        elif status == TW_MT_ARB_LOST:
            self.bus_errors = wrapu16(self.bus_errors + 1)
            self._load_motor()
            m.TWCR = _START
            cost = _COST_ARB_LOST + self.next_extra
        else:  # TW_BUS_ERROR (0x00) or a status a master never expects
            self.bus_errors = wrapu16(self.bus_errors + 1)
            m.TWCR = _STOP
            self._finish()
            cost = _COST_BUS_ERROR
        self.timing.isr_cycles += cost
        return cost

    # --- after a round (main program) -----------------------------------------------
    def update_missing(self) -> int:
        """Compare the last round's answers with the expected BL-Ctrls; returns newly missing bits."""
        now_missing = self.present & ~self.answered & ALL_MOTORS_MASK
        new = now_missing & ~self.missing
        self.missing = now_missing
        return new
