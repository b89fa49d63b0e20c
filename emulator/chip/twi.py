"""The ATmega1284p TWI (I2C) in master mode, timed from TWBR / TWPS.

Information
-----------
SCL frequency is ``F_CPU / (16 + 2 * TWBR * 4**TWPS)``, so one SCL period lasts
``16 + 2 * TWBR * 4**TWPS`` CPU cycles. An address or data byte with its acknowledge bit
takes 9 SCL periods; the emulator gives a START (or repeated START) and a STOP one SCL
period each. Writing TWCR with TWINT = 1 clears TWINT and starts the next action
(START if TWSTA, STOP if TWSTO, else transmit TWDR or receive a byte acknowledged
according to TWEA); when the action ends TWINT is set and TWSR holds the status code of
the datasheet's master transmitter / receiver tables. A STOP sets no TWINT: TWSTO clears
when it has been sent. Writing TWDR while TWINT is low sets TWWC and is ignored.

Slave devices are objects with ``address7`` and the methods of ``TwiDevice``; an address
nobody answers is NACKed (SDA stays high, so a read returns 0xFF). Only master mode is
modelled (the FlightCtrl is the only master on its bus).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final, Protocol

from emulator.chip import iom1284p as io
from emulator.chip.core import Core, vector_bit

_IDLE: Final = 0
_ADDR: Final = 1
_MT: Final = 2
_MR: Final = 3
_TWINT: Final = 1 << io.TWINT
_TWEA: Final = 1 << io.TWEA
_TWSTA: Final = 1 << io.TWSTA
_TWSTO: Final = 1 << io.TWSTO
_TWWC: Final = 1 << io.TWWC
_TWEN: Final = 1 << io.TWEN
_TWIE: Final = 1 << io.TWIE

TwiObserver = Callable[[int, str, int, bool], None]
"""``fn(cycle, kind, value, ack)``; kind is "start", "stop", "addr", "write", "read",
"buserror"."""


class TwiDevice(Protocol):
    """A TWI slave as seen by the bus."""

    address7: int

    def twi_address(self, read: bool, cycle: int) -> bool:
        """Addressed with SLA+R (read) or SLA+W; return True to ACK."""
        ...

    def twi_write(self, byte: int, cycle: int) -> bool:
        """A data byte from the master; return True to ACK."""
        ...

    def twi_read(self, master_ack: bool, cycle: int) -> int:
        """The master reads a byte (it will ACK it if ``master_ack``); return 0..255."""
        ...

    def twi_stop(self, cycle: int) -> None:
        """STOP condition (or repeated START ending the transfer)."""
        ...


class Twi:
    """TWI master with a bus of slave devices (``attach``).

    Observers (docs/emulator.md, "Hooks"): ``bus_observers``, ``fn(cycle, kind, value,
    ack)`` for each bus event (the VCD tracer).
    """

    __slots__ = (
        "_core",
        "twbr",
        "twps",
        "twar",
        "twdr",
        "twcr",
        "status",
        "_state",
        "_read",
        "_dev",
        "_ev",
        "_vbit",
        "devices",
        "bus_observers",
        "_byte_done_cb",
        "_start_done_cb",
        "_stop_done_cb",
        "_slot",
    )

    def __init__(self, core: Core) -> None:
        self._core = core
        self._vbit = vector_bit("TWI")
        self.devices: dict[int, TwiDevice] = {}
        self.bus_observers: list[TwiObserver] = []
        # event callbacks bound once (a bound method made per event is a generic attribute
        # lookup and an allocation in compiled code)
        self._byte_done_cb: Callable[[int], None] = self._byte_done
        self._start_done_cb: Callable[[int], None] = self._start_done
        self._stop_done_cb: Callable[[int], None] = self._stop_done
        self._slot = -1
        """The core event slot of the bus events (``use_event_slot``), -1: the heap."""
        self.reset()
        reg = core.register
        reg("TWBR", self.read_twbr, self.write_twbr)
        reg("TWSR", self.read_twsr, self.write_twsr)
        reg("TWAR", self.read_twar, self.write_twar)
        reg("TWDR", self.read_twdr, self.write_twdr)
        reg("TWCR", self.read_twcr, self.write_twcr)

    def use_event_slot(self) -> None:
        """Schedule the bus events in a core event slot (``Core.claim_event_slot``), if one
        is free, instead of the heap: the TWI keeps one live event (``_ev``), as a slot
        requires, and the motor bus makes ~6,000 of them per second."""
        self._slot = self._core.claim_event_slot()

    def _schedule(self, cycle: int, callback: Callable[[int], None]) -> int:
        """``Core.schedule``, in the TWI's event slot if it has one."""
        k = self._slot
        if k >= 0:
            return self._core.schedule_slot(k, cycle, callback)
        return self._core.schedule(cycle, callback)

    def reset(self) -> None:
        """Reset: TWBR 0, TWSR 0xF8, TWDR 0xFF, TWCR 0, bus released."""
        self.twbr = 0
        self.twps = 0
        self.twar = 0xFE
        self.twdr = 0xFF
        self.twcr = 0
        self.status = io.TW_NO_INFO
        self._state = _IDLE
        self._read = False
        self._dev: TwiDevice | None = None
        self._ev = -1
        self._core.clear_irq(self._vbit)
        self._core.enable_irq(self._vbit, False)

    def attach(self, device: TwiDevice) -> None:
        """Connect a slave at its 7-bit address."""
        if device.address7 in self.devices:
            raise ValueError(f"TWI address {device.address7:#04x} already taken")
        self.devices[device.address7] = device

    def scl_period_cycles(self) -> int:
        """CPU cycles per SCL period: 16 + 2 * TWBR * 4**TWPS."""
        return 16 + 2 * self.twbr * (4**self.twps)

    def byte_cycles(self) -> int:
        """CPU cycles of one byte with its ACK bit (9 SCL periods)."""
        return 9 * self.scl_period_cycles()

    # --- registers ----------------------------------------------------------------------
    def read_twbr(self) -> int:
        return self.twbr

    def write_twbr(self, v: int) -> None:
        self.twbr = v & 0xFF

    def read_twar(self) -> int:
        return self.twar

    def write_twar(self, v: int) -> None:
        self.twar = v & 0xFF

    def read_twdr(self) -> int:
        return self.twdr

    def read_twsr(self) -> int:
        return self.status | self.twps

    def write_twsr(self, v: int) -> None:
        self.twps = v & 3

    def read_twcr(self) -> int:
        v = self.twcr
        if self._core.irq_flags(self._vbit):
            v |= 1 << io.TWINT
        return v

    def write_twdr(self, v: int) -> None:
        if self._core.irq_flags(self._vbit) or self._ev < 0 and self._state == _IDLE:
            self.twdr = v & 0xFF
            self.twcr &= ~(1 << io.TWWC)
        else:
            self.twcr |= 1 << io.TWWC

    def write_twcr(self, v: int) -> None:
        v &= 0xFF
        core = self._core
        core.enable_irq(self._vbit, bool(v & _TWIE))
        keep_wwc = self.twcr & _TWWC
        self.twcr = (v & ~(_TWINT | _TWWC)) | keep_wwc
        if not v & _TWEN:
            self._ev = -1
            self._state = _IDLE
            self.twcr &= ~_TWSTO
            return
        if v & _TWINT:
            core.clear_irq(self._vbit)
            self._begin()

    # --- bus actions --------------------------------------------------------------------
    def _begin(self) -> None:
        now = self._core.now
        # scl_period_cycles(), with 4**TWPS as a shift (mypyc makes ** a generic call)
        per = 16 + 2 * self.twbr * (1 << 2 * self.twps)
        if self.twcr & _TWSTO:
            self._ev = self._schedule(now + per, self._stop_done_cb)
        elif self.twcr & _TWSTA:
            self._ev = self._schedule(now + per, self._start_done_cb)
        elif self._state == _IDLE:
            self._ev = -1  # nothing to do without a START: TWINT stays low
        else:
            if self._state == _MR:
                dev = self._dev
                ack = bool(self.twcr & _TWEA)
                self.twdr = dev.twi_read(ack, now) & 0xFF if dev is not None else 0xFF
            self._ev = self._schedule(now + 9 * per, self._byte_done_cb)

    def _notify(self, kind: str, value: int, ack: bool) -> None:
        now = self._core.now
        for fn in self.bus_observers:
            fn(now, kind, value, ack)

    def _set_twint(self, status: int) -> None:
        self.status = status
        self._core.raise_irq(self._vbit)

    def _start_done(self, seq: int) -> None:
        if seq != self._ev:
            return
        self._ev = -1
        repeated = self._state != _IDLE
        if repeated and self._dev is not None:
            self._dev.twi_stop(self._core.now)
        self._dev = None
        self._state = _ADDR
        if self.bus_observers:
            self._notify("start", 1 if repeated else 0, True)
        self._set_twint(io.TW_REP_START if repeated else io.TW_START)

    def _stop_done(self, seq: int) -> None:
        if seq != self._ev:
            return
        self._ev = -1
        if self._dev is not None:
            self._dev.twi_stop(self._core.now)
        self._dev = None
        self._state = _IDLE
        self.status = io.TW_NO_INFO
        self.twcr &= ~(1 << io.TWSTO)
        if self.bus_observers:
            self._notify("stop", 0, True)
        if self.twcr & (1 << io.TWSTA):  # STOP followed by START
            self._ev = self._schedule(
                self._core.now + self.scl_period_cycles(), self._start_done_cb
            )

    def _byte_done(self, seq: int) -> None:
        if seq != self._ev:
            return
        self._ev = -1
        now = self._core.now
        st = self._state
        if st == _ADDR:
            sla = self.twdr
            self._read = bool(sla & 1)
            dev = self.devices.get(sla >> 1)
            ack = dev is not None and dev.twi_address(self._read, now)
            self._dev = dev if ack else None
            if self.bus_observers:
                self._notify("addr", sla, ack)
            if self._read:
                self._state = _MR
                self._set_twint(io.TW_MR_SLA_ACK if ack else io.TW_MR_SLA_NACK)
            else:
                self._state = _MT
                self._set_twint(io.TW_MT_SLA_ACK if ack else io.TW_MT_SLA_NACK)
        elif st == _MT:
            dev = self._dev
            ack = dev is not None and dev.twi_write(self.twdr, now)
            if self.bus_observers:
                self._notify("write", self.twdr, ack)
            self._set_twint(io.TW_MT_DATA_ACK if ack else io.TW_MT_DATA_NACK)
        else:
            ack = bool(self.twcr & (1 << io.TWEA))
            if self.bus_observers:
                self._notify("read", self.twdr, ack)
            self._set_twint(io.TW_MR_DATA_ACK if ack else io.TW_MR_DATA_NACK)

    def bus_error(self) -> None:
        """An illegal START/STOP on the bus (a faulty slave): status 0x00, TWINT set."""
        self._ev = -1
        self._dev = None
        self._state = _IDLE
        if self.bus_observers:
            self._notify("buserror", 0, False)
        self._set_twint(io.TW_BUS_ERROR)
